#include "lde/comm/packet.hpp"

#include <fmt/format.h>
#include <zlib.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>

#include "lde/comm/fp16.hpp"
#include "lde/core/error.hpp"

namespace lde::comm {

static_assert(std::endian::native == std::endian::little,
              "feature blocks are copied in host order, which must be little-endian");

namespace {

constexpr std::uint8_t kFeatureMagic[4] = {'L', 'D', 'E', 'F'};
constexpr std::uint8_t kRequestMagic[4] = {'L', 'D', 'E', 'R'};
constexpr std::size_t kFeatureCrcOffset = 40;
constexpr std::size_t kRequestCrcOffset = 36;
constexpr int kMaxSide = 65535;
constexpr int kMaxChannels = 65535;

template <typename T>
void put(std::uint8_t* p, T v) {
  for (std::size_t b = 0; b < sizeof(T); ++b)
    p[b] = static_cast<std::uint8_t>(static_cast<std::uint64_t>(v) >> (8 * b));
}

template <typename T>
T get(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (std::size_t b = 0; b < sizeof(T); ++b) v |= static_cast<std::uint64_t>(p[b]) << (8 * b);
  return static_cast<T>(v);
}

// CRC-32 of [0, crc_offset) followed by [crc_offset + 4, size).
std::uint32_t packet_crc(std::span<const std::uint8_t> bytes, std::size_t crc_offset) {
  uLong crc = crc32(0L, Z_NULL, 0);
  crc = crc32(crc, bytes.data(), static_cast<uInt>(crc_offset));
  const std::size_t tail = bytes.size() - crc_offset - 4;
  const std::uint8_t* p = bytes.data() + crc_offset + 4;
  // zlib takes uInt lengths; feed large payloads in pieces.
  std::size_t left = tail;
  while (left > 0) {
    const std::size_t chunk = std::min<std::size_t>(left, 1u << 30);
    crc = crc32(crc, p, static_cast<uInt>(chunk));
    p += chunk;
    left -= chunk;
  }
  return static_cast<std::uint32_t>(crc);
}

// Validates the sizes a header carries; `fail` builds the error.
template <typename Fail>
void check_sizes(long long grid_h, long long grid_w, long long cell_h, long long cell_w,
                 Fail fail) {
  if (grid_h < 1 || grid_h > kMaxSide || grid_w < 1 || grid_w > kMaxSide)
    fail("grid", fmt::format("grid {}x{} is not within 1..{}", grid_h, grid_w, kMaxSide));
  if (cell_h < 1 || cell_h > kMaxSide || cell_w < 1 || cell_w > kMaxSide)
    fail("cell", fmt::format("cell {}x{} is not within 1..{}", cell_h, cell_w, kMaxSide));
}

template <typename Fail>
void check_cells(std::span<const std::uint32_t> cells, std::uint32_t n_cells, Fail fail) {
  for (std::size_t k = 0; k < cells.size(); ++k) {
    if (cells[k] >= n_cells)
      fail("cells",
           fmt::format("index {} at position {} is outside the {} cells", cells[k], k, n_cells));
    if (k > 0 && cells[k] <= cells[k - 1])
      fail("cells", fmt::format("indices not strictly ascending at position {} ({} after {})", k,
                                cells[k], cells[k - 1]));
  }
}

}  // namespace

std::string_view to_string(FeatureDtype dtype) {
  return dtype == FeatureDtype::fp32 ? "fp32" : "fp16";
}

FeatureDtype feature_dtype_from_string(std::string_view name) {
  if (name == "fp32") return FeatureDtype::fp32;
  if (name == "fp16") return FeatureDtype::fp16;
  throw UsageError(fmt::format("unknown feature dtype '{}' (fp32, fp16)", name));
}

std::size_t PacketCost::feature_packet_bytes(std::span<const std::uint32_t> cells,
                                             const CellPartition& partition) const {
  std::size_t bytes = kFeatureHeaderBytes;
  for (std::uint32_t c : cells) bytes += feature_cell_bytes(partition.grids(c));
  return bytes;
}

std::vector<std::uint8_t> encode_features(const PacketHeader& h, std::span<const float> features,
                                          std::span<const std::uint32_t> cells) {
  const std::string what = fmt::format("feature packet (agent {})", h.agent_id);
  auto fail = [&](const std::string& field, const std::string& reason) {
    throw DataError(what, field, reason);
  };
  check_sizes(h.grid_h, h.grid_w, h.cell_h, h.cell_w, fail);
  if (h.channels < 1 || h.channels > kMaxChannels)
    fail("channels", fmt::format("{} channels is not within 1..{}", h.channels, kMaxChannels));
  const CellPartition part(h.grid_h, h.grid_w, h.cell_h, h.cell_w);
  const std::size_t hw = static_cast<std::size_t>(h.grid_h) * h.grid_w;
  if (features.size() != hw * h.channels)
    fail("features", fmt::format("{} values, expected C×H×W = {}×{}×{}", features.size(),
                                 h.channels, h.grid_h, h.grid_w));
  check_cells(cells, part.cells(), fail);

  const PacketCost cost{h.channels, h.dtype};
  std::vector<std::uint8_t> out(cost.feature_packet_bytes(cells, part));
  std::uint8_t* p = out.data();
  std::memcpy(p, kFeatureMagic, 4);
  put<std::uint16_t>(p + 4, kPacketVersion);
  p[6] = static_cast<std::uint8_t>(h.dtype);
  p[7] = 0;
  put<std::int32_t>(p + 8, h.agent_id);
  put<std::uint64_t>(p + 12, h.frame_key);
  put<std::uint32_t>(p + 20, static_cast<std::uint32_t>(h.grid_h));
  put<std::uint32_t>(p + 24, static_cast<std::uint32_t>(h.grid_w));
  put<std::uint32_t>(p + 28, static_cast<std::uint32_t>(h.channels));
  put<std::uint16_t>(p + 32, static_cast<std::uint16_t>(h.cell_h));
  put<std::uint16_t>(p + 34, static_cast<std::uint16_t>(h.cell_w));
  put<std::uint32_t>(p + 36, static_cast<std::uint32_t>(cells.size()));
  std::uint8_t* q = p + kFeatureHeaderBytes;
  for (std::uint32_t c : cells) {
    put<std::uint32_t>(q, c);
    q += 4;
  }

  const std::size_t W = h.grid_w;
  for (std::uint32_t c : cells) {
    const auto b = part.bounds(c);
    const std::size_t run = b.col1 - b.col0;
    for (int ch = 0; ch < h.channels; ++ch) {
      for (int j = b.row0; j < b.row1; ++j) {
        const float* src = features.data() + ch * hw + j * W + b.col0;
        // Branch-free range check (fp32: finite; fp16: |x| < 65520, which rounds to ≤ 65504);
        // the culprit is looked for only when it fails.
        const float limit =
            h.dtype == FeatureDtype::fp32 ? std::numeric_limits<float>::max() : 65520.0f;
        bool ok = true;
        for (std::size_t k = 0; k < run; ++k)
          ok &= h.dtype == FeatureDtype::fp32 ? std::fabs(src[k]) <= limit
                                              : std::fabs(src[k]) < limit;
        if (!ok) {
          for (std::size_t k = 0; k < run; ++k) {
            if (!std::isfinite(src[k]))
              fail("features", fmt::format("non-finite value {} at channel {} row {} col {}",
                                           src[k], ch, j, b.col0 + k));
            if (!(std::fabs(src[k]) < limit))
              fail("features", fmt::format("value {} at channel {} row {} col {} exceeds the fp16 "
                                           "range (±{})",
                                           src[k], ch, j, b.col0 + k, kHalfMax));
          }
        }
        if (h.dtype == FeatureDtype::fp32) {
          std::memcpy(q, src, run * 4);
          q += run * 4;
        } else {
          for (std::size_t k = 0; k < run; ++k) {
            const std::uint16_t v = float_to_half_bits(src[k]);
            std::memcpy(q, &v, 2);  // little-endian host (static_assert above)
            q += 2;
          }
        }
      }
    }
  }
  put<std::uint32_t>(p + kFeatureCrcOffset, packet_crc(out, kFeatureCrcOffset));
  return out;
}

FeaturePacket decode_features(std::span<const std::uint8_t> bytes, const std::string& what) {
  auto fail = [&](const std::string& field, const std::string& reason) {
    throw DataError(what, field, reason);
  };
  const std::size_t n = bytes.size();
  if (n < kFeatureHeaderBytes)
    fail("header",
         fmt::format("truncated: {} bytes, the header alone has {}", n, kFeatureHeaderBytes));
  const std::uint8_t* p = bytes.data();
  if (std::memcmp(p, kFeatureMagic, 4) != 0)
    fail("magic", "not a feature packet (magic is not LDEF)");
  const auto version = get<std::uint16_t>(p + 4);
  if (version != kPacketVersion)
    fail("version",
         fmt::format("version {} is not supported (expected {})", version, kPacketVersion));
  if (p[6] > 1) fail("dtype", fmt::format("unknown dtype code {}", p[6]));
  if (p[7] != 0) fail("flags", fmt::format("reserved flags are {} (expected 0)", p[7]));

  FeaturePacket out;
  PacketHeader& h = out.header;
  h.dtype = static_cast<FeatureDtype>(p[6]);
  h.agent_id = get<std::int32_t>(p + 8);
  h.frame_key = get<std::uint64_t>(p + 12);
  const auto grid_h = get<std::uint32_t>(p + 20), grid_w = get<std::uint32_t>(p + 24);
  const auto channels = get<std::uint32_t>(p + 28);
  const auto cell_h = get<std::uint16_t>(p + 32), cell_w = get<std::uint16_t>(p + 34);
  const auto count = get<std::uint32_t>(p + 36);
  check_sizes(grid_h, grid_w, cell_h, cell_w, fail);
  if (channels < 1 || channels > static_cast<std::uint32_t>(kMaxChannels))
    fail("channels", fmt::format("{} channels is not within 1..{}", channels, kMaxChannels));
  h.grid_h = static_cast<int>(grid_h);
  h.grid_w = static_cast<int>(grid_w);
  h.channels = static_cast<int>(channels);
  h.cell_h = cell_h;
  h.cell_w = cell_w;
  const CellPartition part(h.grid_h, h.grid_w, h.cell_h, h.cell_w);
  if (count > part.cells())
    fail("count", fmt::format("{} cells announced, the grid has {}", count, part.cells()));
  // count ≤ 65535² < 2^32, so 4·count fits easily in size_t.
  const std::size_t index_end = kFeatureHeaderBytes + std::size_t{4} * count;
  if (n < index_end)
    fail("cells",
         fmt::format("truncated: {} bytes, the {} cell indices need {}", n, count, index_end));

  out.cells.resize(count);
  for (std::uint32_t k = 0; k < count; ++k)
    out.cells[k] = get<std::uint32_t>(p + kFeatureHeaderBytes + 4 * k);
  check_cells(out.cells, part.cells(), fail);

  std::size_t values = 0;
  for (std::uint32_t c : out.cells) values += static_cast<std::size_t>(part.grids(c)) * h.channels;
  const std::size_t expected = index_end + values * bytes_per_value(h.dtype);
  if (n < expected) fail("features", fmt::format("truncated: {} bytes, expected {}", n, expected));
  if (n > expected)
    fail("features",
         fmt::format("{} trailing bytes after the {} expected", n - expected, expected));
  const auto stored_crc = get<std::uint32_t>(p + kFeatureCrcOffset);
  const auto crc = packet_crc(bytes, kFeatureCrcOffset);
  if (stored_crc != crc)
    fail("crc32", fmt::format("checksum mismatch (stored {:08x}, computed {:08x}): corrupt packet",
                              stored_crc, crc));

  out.values.resize(values);
  const std::uint8_t* q = p + index_end;
  if (values == 0) {
    // nothing to copy (memcpy from an empty vector's null pointer is undefined)
  } else if (h.dtype == FeatureDtype::fp32) {
    std::memcpy(out.values.data(), q, values * 4);
  } else {
    for (std::size_t k = 0; k < values; ++k) {
      std::uint16_t v;
      std::memcpy(&v, q + 2 * k, 2);
      out.values[k] = half_bits_to_float(v);
    }
  }
  bool ok = true;  // branch-free scan; NaN and ±Inf fail it
  for (std::size_t k = 0; k < values; ++k)
    ok &= std::fabs(out.values[k]) <= std::numeric_limits<float>::max();
  if (!ok) {
    for (std::size_t k = 0; k < values; ++k)
      if (!std::isfinite(out.values[k]))
        fail("features", fmt::format("non-finite value at position {}", k));
  }
  return out;
}

void scatter_features(const FeaturePacket& packet, std::span<float> features,
                      std::span<std::uint8_t> mask) {
  const PacketHeader& h = packet.header;
  const std::string what = fmt::format("feature packet (agent {})", h.agent_id);
  const std::size_t hw = static_cast<std::size_t>(h.grid_h) * h.grid_w;
  if (features.size() != hw * h.channels)
    throw DataError(what, "features",
                    fmt::format("packet is C×H×W = {}×{}×{}, buffer has {} values", h.channels,
                                h.grid_h, h.grid_w, features.size()));
  if (mask.size() != hw)
    throw DataError(
        what, "mask",
        fmt::format("packet grid {}×{}, mask has {} values", h.grid_h, h.grid_w, mask.size()));
  const CellPartition part(h.grid_h, h.grid_w, h.cell_h, h.cell_w);
  std::size_t expected = 0;
  for (std::uint32_t c : packet.cells) {
    if (c >= part.cells()) throw DataError(what, "cells", fmt::format("cell {} out of range", c));
    expected += static_cast<std::size_t>(part.grids(c)) * h.channels;
  }
  if (packet.values.size() != expected)
    throw DataError(what, "values",
                    fmt::format("{} values, the cells need {}", packet.values.size(), expected));
  const float* src = packet.values.data();
  const std::size_t W = h.grid_w;
  for (std::uint32_t c : packet.cells) {
    const auto b = part.bounds(c);
    const std::size_t run = b.col1 - b.col0;
    for (int ch = 0; ch < h.channels; ++ch) {
      for (int j = b.row0; j < b.row1; ++j) {
        std::memcpy(features.data() + ch * hw + j * W + b.col0, src, run * sizeof(float));
        src += run;
      }
    }
    for (int j = b.row0; j < b.row1; ++j)
      std::fill_n(mask.data() + j * W + b.col0, run, std::uint8_t{1});
  }
}

std::vector<std::uint8_t> encode_request(const RequestPacket& r) {
  const std::string what = fmt::format("request packet (agent {})", r.agent_id);
  auto fail = [&](const std::string& field, const std::string& reason) {
    throw DataError(what, field, reason);
  };
  check_sizes(r.grid_h, r.grid_w, r.cell_h, r.cell_w, fail);
  const CellPartition part(r.grid_h, r.grid_w, r.cell_h, r.cell_w);
  check_cells(r.cells, part.cells(), fail);
  std::vector<std::uint8_t> out(PacketCost::request_packet_bytes(r.cells.size()));
  std::uint8_t* p = out.data();
  std::memcpy(p, kRequestMagic, 4);
  put<std::uint16_t>(p + 4, kPacketVersion);
  put<std::uint16_t>(p + 6, 0);
  put<std::int32_t>(p + 8, r.agent_id);
  put<std::uint64_t>(p + 12, r.frame_key);
  put<std::uint32_t>(p + 20, static_cast<std::uint32_t>(r.grid_h));
  put<std::uint32_t>(p + 24, static_cast<std::uint32_t>(r.grid_w));
  put<std::uint16_t>(p + 28, static_cast<std::uint16_t>(r.cell_h));
  put<std::uint16_t>(p + 30, static_cast<std::uint16_t>(r.cell_w));
  put<std::uint32_t>(p + 32, static_cast<std::uint32_t>(r.cells.size()));
  for (std::size_t k = 0; k < r.cells.size(); ++k)
    put<std::uint32_t>(p + kRequestHeaderBytes + 4 * k, r.cells[k]);
  put<std::uint32_t>(p + kRequestCrcOffset, packet_crc(out, kRequestCrcOffset));
  return out;
}

RequestPacket decode_request(std::span<const std::uint8_t> bytes, const std::string& what) {
  auto fail = [&](const std::string& field, const std::string& reason) {
    throw DataError(what, field, reason);
  };
  const std::size_t n = bytes.size();
  if (n < kRequestHeaderBytes)
    fail("header",
         fmt::format("truncated: {} bytes, the header alone has {}", n, kRequestHeaderBytes));
  const std::uint8_t* p = bytes.data();
  if (std::memcmp(p, kRequestMagic, 4) != 0)
    fail("magic", "not a request packet (magic is not LDER)");
  const auto version = get<std::uint16_t>(p + 4);
  if (version != kPacketVersion)
    fail("version",
         fmt::format("version {} is not supported (expected {})", version, kPacketVersion));
  if (get<std::uint16_t>(p + 6) != 0) fail("reserved", "reserved field is not 0");
  RequestPacket r;
  r.agent_id = get<std::int32_t>(p + 8);
  r.frame_key = get<std::uint64_t>(p + 12);
  const auto grid_h = get<std::uint32_t>(p + 20), grid_w = get<std::uint32_t>(p + 24);
  const auto cell_h = get<std::uint16_t>(p + 28), cell_w = get<std::uint16_t>(p + 30);
  const auto count = get<std::uint32_t>(p + 32);
  check_sizes(grid_h, grid_w, cell_h, cell_w, fail);
  r.grid_h = static_cast<int>(grid_h);
  r.grid_w = static_cast<int>(grid_w);
  r.cell_h = cell_h;
  r.cell_w = cell_w;
  const CellPartition part(r.grid_h, r.grid_w, r.cell_h, r.cell_w);
  if (count > part.cells())
    fail("count", fmt::format("{} cells announced, the grid has {}", count, part.cells()));
  const std::size_t expected = kRequestHeaderBytes + std::size_t{4} * count;
  if (n < expected) fail("cells", fmt::format("truncated: {} bytes, expected {}", n, expected));
  if (n > expected)
    fail("cells", fmt::format("{} trailing bytes after the {} expected", n - expected, expected));
  const auto stored_crc = get<std::uint32_t>(p + kRequestCrcOffset);
  const auto crc = packet_crc(bytes, kRequestCrcOffset);
  if (stored_crc != crc)
    fail("crc32", fmt::format("checksum mismatch (stored {:08x}, computed {:08x}): corrupt packet",
                              stored_crc, crc));
  r.cells.resize(count);
  for (std::uint32_t k = 0; k < count; ++k)
    r.cells[k] = get<std::uint32_t>(p + kRequestHeaderBytes + 4 * k);
  check_cells(r.cells, part.cells(), fail);
  return r;
}

}  // namespace lde::comm
