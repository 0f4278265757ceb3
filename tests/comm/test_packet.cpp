#include <gtest/gtest.h>
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <random>

#include "lde/comm/packet.hpp"
#include "lde/core/error.hpp"

namespace lc = lde::comm;

namespace {

std::vector<float> random_features(int C, int H, int W, std::uint32_t seed) {
  std::mt19937 gen(seed);
  std::normal_distribution<float> n(0.0f, 3.0f);
  std::vector<float> f(static_cast<std::size_t>(C) * H * W);
  for (auto& v : f) v = n(gen);
  return f;
}

std::vector<std::uint32_t> random_cells(std::uint32_t n_cells, double p, std::uint32_t seed) {
  std::mt19937 gen(seed);
  std::bernoulli_distribution take(p);
  std::vector<std::uint32_t> c;
  for (std::uint32_t k = 0; k < n_cells; ++k)
    if (take(gen)) c.push_back(k);
  return c;
}

lc::PacketHeader header(int C, int H, int W, int a, lc::FeatureDtype dt) {
  lc::PacketHeader h;
  h.agent_id = 3;
  h.frame_key = 0x1122334455667788ULL;
  h.grid_h = H;
  h.grid_w = W;
  h.channels = C;
  h.cell_h = a;
  h.cell_w = a;
  h.dtype = dt;
  return h;
}

// Rewrites the CRC of a feature packet after a deliberate edit, so only the bounds checks stand
// between the edit and the decoder.
void fix_crc(std::vector<std::uint8_t>& b, std::size_t crc_offset) {
  uLong crc = crc32(0L, Z_NULL, 0);
  crc = crc32(crc, b.data(), static_cast<uInt>(crc_offset));
  crc = crc32(crc, b.data() + crc_offset + 4, static_cast<uInt>(b.size() - crc_offset - 4));
  for (int k = 0; k < 4; ++k) b[crc_offset + k] = static_cast<std::uint8_t>(crc >> (8 * k));
}

template <typename T>
void poke(std::vector<std::uint8_t>& b, std::size_t off, T v) {
  for (std::size_t k = 0; k < sizeof(T); ++k)
    b[off + k] = static_cast<std::uint8_t>(static_cast<std::uint64_t>(v) >> (8 * k));
}

}  // namespace

TEST(Packet, SizeIsHeaderPlusExactPerCellCost) {
  const lc::CellPartition p(10, 9, 4, 4);
  const lc::PacketCost cost{64, lc::FeatureDtype::fp32};
  // A full 4×4 cell: 4 index bytes + 64 channels · 16 grids · 4 bytes = 4100.
  EXPECT_EQ(cost.feature_cell_bytes(16), 4100u);
  const std::vector<std::uint32_t> cells{0, 8};  // 16 grids + 2 grids (ragged corner)
  EXPECT_EQ(cost.feature_packet_bytes(cells, p), 44u + 4100u + (4u + 64u * 2u * 4u));
  const lc::PacketCost half{64, lc::FeatureDtype::fp16};
  EXPECT_EQ(half.feature_cell_bytes(16), 4u + 64u * 16u * 2u);
  EXPECT_EQ(lc::PacketCost::request_packet_bytes(0), 40u);
  EXPECT_EQ(lc::PacketCost::request_packet_bytes(5), 60u);
  const auto f = random_features(64, 10, 9, 1);
  EXPECT_EQ(lc::encode_features(header(64, 10, 9, 4, lc::FeatureDtype::fp32), f, cells).size(),
            cost.feature_packet_bytes(cells, p));
  EXPECT_EQ(lc::encode_features(header(64, 10, 9, 4, lc::FeatureDtype::fp16), f, cells).size(),
            half.feature_packet_bytes(cells, p));
}

TEST(Packet, RoundTripFp32IsExact) {
  for (auto [C, H, W, a] :
       {std::array{3, 10, 9, 4}, std::array{1, 1, 1, 4}, std::array{5, 17, 16, 4},
        std::array{2, 8, 8, 1}, std::array{4, 6, 7, 8}}) {
    const auto hd = header(C, H, W, a, lc::FeatureDtype::fp32);
    const lc::CellPartition p(H, W, a, a);
    const auto f = random_features(C, H, W, 7 + H);
    const auto cells = random_cells(p.cells(), 0.5, 3 + W);
    const auto bytes = lc::encode_features(hd, f, cells);
    const auto pk = lc::decode_features(bytes);
    EXPECT_EQ(pk.header, hd);
    EXPECT_EQ(pk.cells, cells);
    std::vector<float> out(f.size(), 0.0f);
    std::vector<std::uint8_t> mask(H * W, 0);
    lc::scatter_features(pk, out, mask);
    const auto expect_mask = lc::grid_mask(cells, p);
    EXPECT_EQ(mask, expect_mask);
    for (int c = 0; c < C; ++c)
      for (int g = 0; g < H * W; ++g) {
        const std::size_t i = static_cast<std::size_t>(c) * H * W + g;
        ASSERT_EQ(out[i], expect_mask[g] ? f[i] : 0.0f)
            << "channel " << c << " grid " << g;  // bit-exact
      }
  }
}

TEST(Packet, RoundTripFp16WithinHalfUlp) {
  const int C = 6, H = 13, W = 11;
  const auto hd = header(C, H, W, 4, lc::FeatureDtype::fp16);
  const lc::CellPartition p(H, W, 4, 4);
  auto f = random_features(C, H, W, 5);
  f[0] = 1e-6f;      // fp16 subnormal
  f[1] = -65504.0f;  // largest magnitude
  f[2] = 0.0f;
  std::vector<std::uint32_t> cells(p.cells());
  for (std::uint32_t k = 0; k < p.cells(); ++k) cells[k] = k;
  const auto pk = lc::decode_features(lc::encode_features(hd, f, cells));
  std::vector<float> out(f.size(), 0.0f);
  std::vector<std::uint8_t> mask(H * W, 0);
  lc::scatter_features(pk, out, mask);
  for (std::size_t i = 0; i < f.size(); ++i) {
    const double bound = std::max(std::ldexp(std::fabs(double(f[i])), -11), std::ldexp(1.0, -25));
    ASSERT_LE(std::fabs(double(out[i]) - double(f[i])), bound) << i;
  }
  EXPECT_EQ(out[1], -65504.0f);
}

TEST(Packet, EmptyPacketRoundTrips) {
  const auto hd = header(2, 4, 4, 4, lc::FeatureDtype::fp32);
  const auto bytes = lc::encode_features(hd, random_features(2, 4, 4, 1), {});
  EXPECT_EQ(bytes.size(), lc::kFeatureHeaderBytes);
  const auto pk = lc::decode_features(bytes);
  EXPECT_TRUE(pk.cells.empty());
  EXPECT_TRUE(pk.values.empty());
}

TEST(Packet, EncodeRejectsBadInput) {
  const auto hd = header(2, 4, 4, 2, lc::FeatureDtype::fp32);
  auto f = random_features(2, 4, 4, 1);
  const std::vector<std::uint32_t> unsorted{2, 1}, dup{1, 1}, outside{4}, ok{0, 3};
  EXPECT_THROW((void)lc::encode_features(hd, f, unsorted), lde::DataError);
  EXPECT_THROW((void)lc::encode_features(hd, f, dup), lde::DataError);
  EXPECT_THROW((void)lc::encode_features(hd, f, outside), lde::DataError);
  std::vector<float> short_f(f.begin(), f.end() - 1);
  EXPECT_THROW((void)lc::encode_features(hd, short_f, ok), lde::DataError);
  f[4 * 4 + 0] = std::nanf("");  // channel 1, grid (0,0): cell 0
  EXPECT_THROW((void)lc::encode_features(hd, f, ok), lde::DataError);
  f[4 * 4 + 0] = 1.0f;
  auto h16 = hd;
  h16.dtype = lc::FeatureDtype::fp16;
  f[3] = 70000.0f;  // grid (0,3): cell 1 (not selected) — fine
  EXPECT_NO_THROW((void)lc::encode_features(h16, f, ok));
  f[0] = 70000.0f;  // grid (0,0): cell 0 — beyond fp16
  EXPECT_THROW((void)lc::encode_features(h16, f, ok), lde::DataError);
  auto bad = hd;
  bad.channels = 0;
  EXPECT_THROW((void)lc::encode_features(bad, f, ok), lde::DataError);
}

TEST(Packet, EveryTruncationIsADataError) {
  const auto hd = header(3, 9, 10, 4, lc::FeatureDtype::fp16);
  const lc::CellPartition p(9, 10, 4, 4);
  const auto bytes =
      lc::encode_features(hd, random_features(3, 9, 10, 2), random_cells(p.cells(), 0.6, 1));
  for (std::size_t n = 0; n < bytes.size(); ++n) {
    const std::vector<std::uint8_t> cut(bytes.begin(), bytes.begin() + n);
    EXPECT_THROW((void)lc::decode_features(cut), lde::DataError) << n;
  }
  auto longer = bytes;
  longer.push_back(0);
  EXPECT_THROW((void)lc::decode_features(longer), lde::DataError);
  EXPECT_NO_THROW((void)lc::decode_features(bytes));
}

TEST(Packet, RandomCorruptionIsAlwaysDetected) {
  std::mt19937 gen(99);
  for (auto dt : {lc::FeatureDtype::fp32, lc::FeatureDtype::fp16}) {
    const auto hd = header(4, 12, 12, 4, dt);
    const lc::CellPartition p(12, 12, 4, 4);
    const auto bytes =
        lc::encode_features(hd, random_features(4, 12, 12, 3), random_cells(p.cells(), 0.5, 4));
    std::uniform_int_distribution<std::size_t> pos(0, bytes.size() - 1);
    std::uniform_int_distribution<int> nflip(1, 8), val(1, 255);
    for (int it = 0; it < 3000; ++it) {
      auto b = bytes;
      const int k = nflip(gen);
      for (int f = 0; f < k; ++f) b[pos(gen)] ^= static_cast<std::uint8_t>(val(gen));
      if (b == bytes) continue;
      // CRC-32 misses a random corruption with probability 2^-32; the seed is fixed.
      EXPECT_THROW((void)lc::decode_features(b), lde::DataError) << "iteration " << it;
    }
  }
}

TEST(Packet, BoundsChecksHoldEvenWithAValidChecksum) {
  const auto hd = header(2, 9, 10, 4, lc::FeatureDtype::fp32);
  const lc::CellPartition p(9, 10, 4, 4);  // 3 × 3 cells
  const std::vector<std::uint32_t> cells{0, 4, 8};
  const auto bytes = lc::encode_features(hd, random_features(2, 9, 10, 3), cells);
  auto expect_bad = [&](auto edit, const char* field) {
    auto b = bytes;
    edit(b);
    fix_crc(b, 40);
    try {
      (void)lc::decode_features(b);
      ADD_FAILURE() << "accepted an edited " << field;
    } catch (const lde::DataError& e) {
      EXPECT_EQ(e.field(), field) << e.what();
    }
  };
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 36, 10); }, "count");  // > 9 cells
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 36, 0xffffffffu); }, "count");
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 36, 2); }, "features");  // trailing bytes
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 36, 4); }, "cells");  // 4th index = feature bits
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 20, 0); }, "grid");
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 24, 70000); }, "grid");
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 28, 0); }, "channels");
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 28, 3); }, "features");  // size no longer matches
  expect_bad([](auto& b) { poke<std::uint16_t>(b, 32, 0); }, "cell");
  expect_bad([](auto& b) { poke<std::uint16_t>(b, 32, 2); },
             "features");  // 2×4 cells: blocks smaller
  expect_bad([](auto& b) { b[6] = 7; }, "dtype");
  expect_bad([](auto& b) { b[7] = 1; }, "flags");
  expect_bad([](auto& b) { poke<std::uint16_t>(b, 4, 2); }, "version");
  expect_bad([](auto& b) { b[0] = 'X'; }, "magic");
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 44 + 4, 0); }, "cells");  // not ascending
  expect_bad([](auto& b) { poke<std::uint32_t>(b, 44 + 8, 9); }, "cells");  // out of range
  expect_bad(
      [](auto& b) {
        const std::uint32_t nan = 0x7fc00000u;
        std::memcpy(&b[44 + 12], &nan, 4);
      },
      "features");
}

TEST(Packet, ArbitraryBytesNeverCrash) {
  std::mt19937 gen(5);
  std::uniform_int_distribution<int> byte(0, 255), len(0, 400);
  int rejected = 0;
  for (int it = 0; it < 2000; ++it) {
    std::vector<std::uint8_t> b(len(gen));
    for (auto& x : b) x = static_cast<std::uint8_t>(byte(gen));
    if (it % 2 == 0 && b.size() >= 8) {  // a plausible start makes the decoder go further
      std::memcpy(b.data(), "LDEF", 4);
      b[4] = 1, b[5] = 0, b[6] = static_cast<std::uint8_t>(it % 4 == 0), b[7] = 0;
    }
    try {
      (void)lc::decode_features(b);
    } catch (const lde::DataError&) {
      ++rejected;
    }
    try {
      (void)lc::decode_request(b);
    } catch (const lde::DataError&) {
      ++rejected;
    }
  }
  EXPECT_EQ(rejected, 4000);
}

TEST(Packet, RequestRoundTripAndCorruption) {
  lc::RequestPacket r;
  r.agent_id = 7;
  r.frame_key = 42;
  r.grid_h = 9;
  r.grid_w = 10;
  r.cell_h = 4;
  r.cell_w = 3;
  r.cells = {0, 2, 5, 11};
  const auto bytes = lc::encode_request(r);
  EXPECT_EQ(bytes.size(), lc::PacketCost::request_packet_bytes(4));
  EXPECT_EQ(lc::decode_request(bytes), r);
  for (std::size_t n = 0; n < bytes.size(); ++n)
    EXPECT_THROW((void)lc::decode_request(std::span(bytes).first(n)), lde::DataError);
  for (std::size_t k = 0; k < bytes.size(); ++k) {
    auto b = bytes;
    b[k] ^= 0x10;
    EXPECT_THROW((void)lc::decode_request(b), lde::DataError) << k;
  }
  auto b = bytes;
  poke<std::uint32_t>(b, 40 + 12, 12);  // past the 3 × 4 = 12 cells
  fix_crc(b, 36);
  EXPECT_THROW((void)lc::decode_request(b), lde::DataError);
  r.cells = {3, 3};
  EXPECT_THROW((void)lc::encode_request(r), lde::DataError);
  // A request is not a feature packet and vice versa.
  EXPECT_THROW((void)lc::decode_features(bytes), lde::DataError);
}

TEST(Packet, ScatterChecksBufferShapes) {
  const auto hd = header(2, 4, 4, 2, lc::FeatureDtype::fp32);
  const auto pk = lc::decode_features(
      lc::encode_features(hd, random_features(2, 4, 4, 1), std::vector<std::uint32_t>{1}));
  std::vector<float> f(2 * 16);
  std::vector<std::uint8_t> m(16);
  EXPECT_NO_THROW(lc::scatter_features(pk, f, m));
  std::vector<float> small(16);
  EXPECT_THROW(lc::scatter_features(pk, small, m), lde::DataError);
  std::vector<std::uint8_t> small_m(15);
  EXPECT_THROW(lc::scatter_features(pk, f, small_m), lde::DataError);
}

TEST(Packet, DtypeNames) {
  EXPECT_EQ(lc::feature_dtype_from_string("fp16"), lc::FeatureDtype::fp16);
  EXPECT_EQ(lc::to_string(lc::FeatureDtype::fp32), "fp32");
  EXPECT_THROW((void)lc::feature_dtype_from_string("bf16"), lde::UsageError);
}
