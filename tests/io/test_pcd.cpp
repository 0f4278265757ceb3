// PCD reader/writer: hand-written fixtures (tests/fixtures/io/pcd), files encoded here byte by byte from
// the PCL format documentation (binary: row-major records; binary_compressed: two little-endian
// uint32 sizes, then LZF of the column-major data), and our own writer.
#include <gtest/gtest.h>
#include <liblzf/lzf.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "lde/core/error.hpp"
#include "lde/io/pcd.hpp"

namespace fs = std::filesystem;
using lde::io::PcdEncoding;
using lde::io::PcdField;

namespace {

const fs::path kData = fs::path(LDE_TEST_DATA_DIR) / "io" / "pcd";

// One point = the values of every element of every field, in header order.
using Row = std::vector<double>;

void put(std::string& out, const PcdField& f, double v) {
  unsigned char b[8];
  if (f.type == 'F') {
    if (f.size == 4) {
      float x = static_cast<float>(v);
      std::memcpy(b, &x, 4);
    } else {
      std::memcpy(b, &v, 8);
    }
  } else if (f.type == 'U') {
    std::uint64_t x = static_cast<std::uint64_t>(v);
    std::memcpy(b, &x, 8);
  } else {
    std::int64_t x = static_cast<std::int64_t>(v);
    std::memcpy(b, &x, 8);
  }
  out.append(reinterpret_cast<const char*>(b), f.size);
}

// Encodes a PCD file from the documentation's description (independent of the library's writer).
std::string encode(const std::vector<PcdField>& fields, const std::vector<Row>& rows,
                   PcdEncoding enc, std::size_t width = 0, std::size_t height = 1) {
  if (width == 0) width = rows.size();
  std::string h = "# test\nVERSION 0.7\nFIELDS";
  for (auto& f : fields) h += " " + f.name;
  h += "\nSIZE";
  for (auto& f : fields) h += " " + std::to_string(f.size);
  h += "\nTYPE";
  for (auto& f : fields) h += std::string(" ") + f.type;
  h += "\nCOUNT";
  for (auto& f : fields) h += " " + std::to_string(f.count);
  h += "\nWIDTH " + std::to_string(width) + "\nHEIGHT " + std::to_string(height) +
       "\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + std::to_string(rows.size()) + "\n";
  if (enc == PcdEncoding::ascii) {
    h += "DATA ascii\n";
    for (auto& r : rows) {
      for (std::size_t i = 0; i < r.size(); ++i) {
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.17g", r[i]);
        if (i) h += ' ';
        h += buf;
      }
      h += "\n";
    }
    return h;
  }
  if (enc == PcdEncoding::binary) {
    h += "DATA binary\n";
    for (auto& r : rows) {
      std::size_t k = 0;
      for (auto& f : fields)
        for (int c = 0; c < f.count; ++c) put(h, f, r[k++]);
    }
    return h;
  }
  h += "DATA binary_compressed\n";
  std::string cols;
  std::size_t first = 0;
  for (auto& f : fields) {
    for (auto& r : rows)
      for (int c = 0; c < f.count; ++c) put(cols, f, r[first + c]);
    first += f.count;
  }
  std::vector<char> packed(cols.size() * 2 + 64);
  unsigned csize = cols.empty() ? 0 : lzf_compress(cols.data(), cols.size(), packed.data(), packed.size());
  std::uint32_t words[2] = {csize, static_cast<std::uint32_t>(cols.size())};
  h.append(reinterpret_cast<const char*>(words), 8);
  h.append(packed.data(), csize);
  return h;
}

// Expects a DataError naming `source` and `field`.
template <typename F>
void expect_data_error(F&& f, const std::string& source, const std::string& field) {
  try {
    f();
    FAIL() << "no error; expected DataError on " << field;
  } catch (const lde::DataError& e) {
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_NE(std::string(e.what()).find(source), std::string::npos) << e.what();
  }
}

const std::vector<PcdField> kMixed{{"intensity", 1, 'U', 1}, {"_", 1, 'U', 3}, {"z", 8, 'F', 1},
                                   {"ring", 2, 'U', 1},      {"x", 2, 'I', 1}, {"y", 4, 'F', 1},
                                   {"normal", 4, 'F', 2}};
const std::vector<Row> kMixedRows{{255, 0, 0, 0, 1.0000000001, 7, -3, 0.5, 0.1, 0.2},
                                  {0, 1, 2, 3, -2.5, 65535, 12, -0.25, 0, 0},
                                  {51, 0, 0, 0, NAN, 1, 0, 0, 0, 0},
                                  {102, 9, 9, 9, 100.25, 0, -32768, 1e3, 1, 1}};

void expect_mixed(const lde::core::PointCloud& c) {
  ASSERT_EQ(c.size(), 3u);  // the NaN point is dropped
  const std::vector<float> want{-3, 0.5f, 1.0f, 1.0f, 12, -0.25f, -2.5f, 0.0f,
                                -32768, 1000, 100.25f, 0.4f};
  for (std::size_t i = 0; i < want.size(); ++i) EXPECT_FLOAT_EQ(c.xyzi[i], want[i]) << i;
}

}  // namespace

TEST(Pcd, HandWrittenAsciiDropsNan) {
  lde::io::PcdReadInfo info;
  auto c = lde::io::read_pcd(kData / "ascii_xyzi.pcd", {}, &info);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(info.dropped_non_finite, 1u);
  EXPECT_EQ(info.header.encoding, PcdEncoding::ascii);
  EXPECT_EQ(info.intensity_source, lde::io::PcdReadInfo::IntensitySource::field);
  const std::vector<float> want{1.5f, -2.25f, 0.125f, 0.75f, -10, 20.5f, -1.75f, 0, 30, 0.4f, -5, 1};
  EXPECT_EQ(c.xyzi, want);
}

TEST(Pcd, HandWrittenMixedFieldsOrganisedCloud) {
  lde::io::PcdReadInfo info;
  auto c = lde::io::read_pcd(kData / "ascii_mixed.pcd", {.intensity_scale = 1.0 / 255.0}, &info);
  EXPECT_EQ(info.header.width, 2u);
  EXPECT_EQ(info.header.height, 2u);
  EXPECT_EQ(info.header.version, ".7");
  EXPECT_EQ(info.header.point_bytes(), 1u + 3u + 8u + 2u + 2u + 4u + 8u);
  expect_mixed(c);
}

TEST(Pcd, MixedFieldsSameInEveryEncoding) {
  for (auto enc : {PcdEncoding::ascii, PcdEncoding::binary, PcdEncoding::binary_compressed}) {
    SCOPED_TRACE(static_cast<int>(enc));
    const std::string bytes = encode(kMixed, kMixedRows, enc, 2, 2);
    lde::io::PcdReadInfo info;
    auto c = lde::io::parse_pcd(bytes, "mixed.pcd", {.intensity_scale = 1.0 / 255.0}, &info);
    EXPECT_EQ(info.header.encoding, enc);
    expect_mixed(c);
  }
}

TEST(Pcd, EveryTypeAndSizeReadsBack) {
  // x as each integer type/size at its extreme values, y as F8, z as F4.
  for (char type : {'U', 'I'}) {
    for (int size : {1, 2, 4, 8}) {
      SCOPED_TRACE(std::string(1, type) + std::to_string(size));
      const double hi = type == 'U' ? (size == 8 ? 4294967296.0 : std::ldexp(1.0, 8 * size) - 1)
                                    : (size == 8 ? -4294967296.0 : -std::ldexp(1.0, 8 * size - 1));
      std::vector<PcdField> f{{"z", 4, 'F', 1}, {"x", size, type, 1}, {"y", 8, 'F', 1}};
      std::vector<Row> rows{{0.5, hi, -1e-3}, {-7, 1, 123.0}};
      for (auto enc : {PcdEncoding::ascii, PcdEncoding::binary, PcdEncoding::binary_compressed}) {
        auto c = lde::io::parse_pcd(encode(f, rows, enc), "types.pcd");
        ASSERT_EQ(c.size(), 2u);
        EXPECT_FLOAT_EQ(c.xyzi[0], static_cast<float>(hi));
        EXPECT_FLOAT_EQ(c.xyzi[1], -1e-3f);
        EXPECT_FLOAT_EQ(c.xyzi[2], 0.5f);
        EXPECT_EQ(c.xyzi[3], 0.0f);  // no intensity field
        EXPECT_FLOAT_EQ(c.xyzi[4], 1.0f);
      }
    }
  }
}

TEST(Pcd, IntensityAbsentIsZero) {
  lde::io::PcdReadInfo info;
  auto c = lde::io::read_pcd(kData / "no_intensity.pcd", {}, &info);
  EXPECT_EQ(info.intensity_source, lde::io::PcdReadInfo::IntensitySource::none);
  const std::vector<float> want{2, 1, 3, 0, -5, -4, -6, 0};  // fields were y x z
  EXPECT_EQ(c.xyzi, want);
}

TEST(Pcd, Open3dRgbRedChannelIsIntensity) {
  lde::io::PcdReadInfo info;
  auto c = lde::io::read_pcd(kData / "open3d_rgb.pcd", {}, &info);
  EXPECT_EQ(info.intensity_source, lde::io::PcdReadInfo::IntensitySource::rgb_red);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_FLOAT_EQ(c.intensity(0), 1.0f);
  EXPECT_FLOAT_EQ(c.intensity(1), 128.0f / 255.0f);
  EXPECT_FLOAT_EQ(c.intensity(2), 0.0f);
  EXPECT_EQ(c.point(2), Eigen::Vector3f(7, 8, 9));
}

TEST(Pcd, NonFiniteDroppedInBinary) {
  std::vector<PcdField> f{{"x", 4, 'F', 1}, {"y", 4, 'F', 1}, {"z", 4, 'F', 1}, {"intensity", 4, 'F', 1}};
  std::vector<Row> rows{{1, 2, 3, 0.5}, {INFINITY, 0, 0, 0}, {0, 0, 0, NAN}, {4, 5, 6, 0.25}};
  for (auto enc : {PcdEncoding::binary, PcdEncoding::binary_compressed}) {
    lde::io::PcdReadInfo info;
    auto c = lde::io::parse_pcd(encode(f, rows, enc), "nan.pcd", {}, &info);
    EXPECT_EQ(info.dropped_non_finite, 2u);
    const std::vector<float> want{1, 2, 3, 0.5f, 4, 5, 6, 0.25f};
    EXPECT_EQ(c.xyzi, want);
  }
}

TEST(Pcd, WriterRoundTripIsBitExact) {
  std::mt19937 rng(7);
  std::normal_distribution<float> g(0.0f, 30.0f);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  lde::core::PointCloud cloud;
  for (int i = 0; i < 5000; ++i) cloud.push_back(g(rng), g(rng), g(rng) * 0.1f, u(rng));
  cloud.push_back(1e-30f, -0.0f, 3.4e38f, 1.0f);
  for (auto enc : {PcdEncoding::ascii, PcdEncoding::binary, PcdEncoding::binary_compressed}) {
    for (bool rgb : {false, true}) {
      SCOPED_TRACE(static_cast<int>(enc) * 2 + rgb);
      const std::string bytes = lde::io::encode_pcd(cloud, {.encoding = enc, .rgb_intensity = rgb});
      lde::io::PcdReadInfo info;
      auto back = lde::io::parse_pcd(bytes, "rt.pcd", {}, &info);
      EXPECT_EQ(info.header.fields.size(), rgb ? 5u : 4u);
      ASSERT_EQ(back.size(), cloud.size());
      EXPECT_EQ(std::memcmp(back.data(), cloud.data(), cloud.xyzi.size() * 4), 0);
    }
  }
}

TEST(Pcd, WrittenRgbFieldCarriesIntensityForOpen3d) {
  lde::core::PointCloud cloud;
  cloud.xyzi = {1, 2, 3, 0.5f, 4, 5, 6, 1.7f};  // 1.7: clamped to 255 in the colour, exact in `intensity`
  const std::string bytes = lde::io::encode_pcd(cloud, {.encoding = PcdEncoding::binary, .rgb_intensity = true});
  std::size_t off = 0;
  auto h = lde::io::parse_pcd_header(bytes, "rgb.pcd", &off);
  ASSERT_EQ(h.find("rgb"), 4);
  std::uint32_t bits0, bits1;
  std::memcpy(&bits0, bytes.data() + off + 16, 4);
  std::memcpy(&bits1, bytes.data() + off + 36, 4);
  EXPECT_EQ(bits0, 128u << 16);  // round(0.5·255) = 128 in the red byte
  EXPECT_EQ(bits1, 255u << 16);
  // A reader that only knows rgb (drop the intensity field) gets red/255.
  std::string rgb_only = bytes;
  const std::string from = "FIELDS x y z intensity rgb";
  rgb_only.replace(rgb_only.find(from), from.size(), "FIELDS x y z _ rgb");
  auto c = lde::io::parse_pcd(rgb_only, "rgb_only.pcd");
  EXPECT_FLOAT_EQ(c.intensity(0), 128.0f / 255.0f);
  EXPECT_FLOAT_EQ(c.intensity(1), 1.0f);
}

TEST(Pcd, EmptyCloudRoundTrips) {
  for (auto enc : {PcdEncoding::ascii, PcdEncoding::binary, PcdEncoding::binary_compressed}) {
    auto back = lde::io::parse_pcd(lde::io::encode_pcd({}, {.encoding = enc}), "empty.pcd");
    EXPECT_TRUE(back.empty());
  }
}

TEST(Pcd, WritePcdFileIsReadable) {
  const fs::path dir = fs::path(LDE_BINARY_DIR) / "test_pcd_tmp";
  fs::create_directories(dir);
  lde::core::PointCloud cloud;
  cloud.xyzi = {-1.25f, 2.5f, 0.75f, 0.125f};
  lde::io::write_pcd(dir / "one.pcd", cloud, {.encoding = PcdEncoding::binary_compressed});
  EXPECT_EQ(lde::io::read_pcd(dir / "one.pcd"), cloud);
  fs::remove_all(dir);
}

TEST(PcdMalformed, WidthTimesHeightMismatch) {
  expect_data_error([] { lde::io::read_pcd(kData / "bad_points.pcd"); }, "bad_points.pcd", "POINTS");
}

TEST(PcdMalformed, HeaderKeys) {
  const std::string ok = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
  EXPECT_EQ(lde::io::parse_pcd(ok, "ok.pcd").size(), 1u);
  auto with = [&](const std::string& from, const std::string& to) {
    std::string s = ok;
    s.replace(s.find(from), from.size(), to);
    return s;
  };
  const std::vector<std::tuple<std::string, std::string, std::string>> cases{
      {"SIZE 4 4 4", "SIZE 4 4", "SIZE"},
      {"TYPE F F F", "TYPE F F", "TYPE"},
      {"COUNT 1 1 1", "COUNT 1 1 1 1", "COUNT"},
      {"TYPE F F F", "TYPE F X F", "TYPE"},
      {"SIZE 4 4 4", "SIZE 4 2 4", "SIZE"},
      {"COUNT 1 1 1", "COUNT 1 2 1", "COUNT"},
      {"COUNT 1 1 1", "COUNT 1 0 1", "COUNT"},
      {"FIELDS x y z", "FIELDS x q z", "FIELDS"},
      {"FIELDS x y z", "FIELDS x y x", "FIELDS"},
      {"TYPE F F F\n", "", "TYPE"},
      {"WIDTH 1\n", "", "WIDTH"},
      {"WIDTH 1", "WIDTH one", "WIDTH"},
      {"HEIGHT 1\n", "HEIGHT 1\nHEIGHT 1\n", "HEIGHT"},
      {"DATA ascii", "DATA zip", "DATA"},
      {"DATA ascii\n1 2 3\n", "", "DATA"},
      {"VERSION 0.7", "VERSION 0.7\nCOLOR red", "COLOR"},
      {"1 2 3", "1 2", "DATA"},
      {"1 2 3", "1 two 3", "DATA"},
      {"1 2 3", "1 2 3\n4 5 6", "DATA"},
      {"POINTS 1", "POINTS 2", "POINTS"},
  };
  for (const auto& [from, to, field] : cases) {
    SCOPED_TRACE(to);
    expect_data_error([&] { lde::io::parse_pcd(with(from, to), "case.pcd"); }, "case.pcd", field);
  }
  // More POINTS than data lines: WIDTH, HEIGHT and POINTS agree, the data is short.
  std::string short_data = with("WIDTH 1", "WIDTH 2");
  short_data = short_data.replace(short_data.find("POINTS 1"), 8, "POINTS 2");
  expect_data_error([&] { lde::io::parse_pcd(short_data, "short.pcd"); }, "short.pcd", "DATA");
  // U1 out of range in ascii.
  const std::string u1 = "FIELDS x y z intensity\nSIZE 4 4 4 1\nTYPE F F F U\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3 256\n";
  expect_data_error([&] { lde::io::parse_pcd(u1, "u1.pcd"); }, "u1.pcd", "DATA");
}

TEST(PcdMalformed, TruncatedBinaryAndCompressed) {
  std::vector<PcdField> f{{"x", 4, 'F', 1}, {"y", 4, 'F', 1}, {"z", 4, 'F', 1}};
  std::vector<Row> rows{{1, 2, 3}, {4, 5, 6}, {7, 8, 9}};
  const std::string bin = encode(f, rows, PcdEncoding::binary);
  expect_data_error([&] { lde::io::parse_pcd(bin.substr(0, bin.size() - 1), "trunc.pcd"); },
                    "trunc.pcd", "DATA");
  const std::string comp = encode(f, rows, PcdEncoding::binary_compressed);
  expect_data_error([&] { lde::io::parse_pcd(comp.substr(0, comp.size() - 3), "ctrunc.pcd"); },
                    "ctrunc.pcd", "DATA");
  expect_data_error([&] { lde::io::parse_pcd(comp.substr(0, comp.find("DATA") + 26), "nowords.pcd"); },
                    "nowords.pcd", "DATA");
  // Uncompressed size that disagrees with the header.
  std::string wrong = comp;
  const std::size_t words = wrong.find("binary_compressed\n") + 18;
  std::uint32_t bad = 4 * 9 + 4;
  std::memcpy(wrong.data() + words + 4, &bad, 4);
  expect_data_error([&] { lde::io::parse_pcd(wrong, "wrongsize.pcd"); }, "wrongsize.pcd", "DATA");
  // Corrupted LZF stream.
  std::string corrupt = comp;
  for (std::size_t i = words + 8; i < corrupt.size(); ++i) corrupt[i] = static_cast<char>(0xFF);
  expect_data_error([&] { lde::io::parse_pcd(corrupt, "corrupt.pcd"); }, "corrupt.pcd", "DATA");
}

TEST(PcdMalformed, HugePointCountsDoNotAllocate) {
  // A forged header must be rejected from the data size, not by trying to allocate POINTS.
  const std::string head = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 4000000000\nHEIGHT 1000\n";
  expect_data_error([&] { lde::io::parse_pcd(head + "DATA ascii\n1 2 3\n", "huge_a.pcd"); }, "huge_a.pcd", "DATA");
  expect_data_error([&] { lde::io::parse_pcd(head + "DATA binary\n123456789012", "huge_b.pcd"); }, "huge_b.pcd",
                    "DATA");
  // binary_compressed: 1000 points of 12 bytes promised by a 20-byte stream.
  std::string c = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1000000\nHEIGHT 1\nDATA binary_compressed\n";
  std::uint32_t words[2] = {20, 12000000};
  c.append(reinterpret_cast<const char*>(words), 8);
  c.append(20, '\x01');
  expect_data_error([&] { lde::io::parse_pcd(c, "huge_c.pcd"); }, "huge_c.pcd", "DATA");
  // ascii: a huge COUNT on a few bytes of data (2^31 - 1 doubles a point; scripts/malformed.sh
  // found it as std::bad_alloc, an internal error).
  std::string a = "FIELDS x y z intensity\nSIZE 4 4 4 8\nTYPE F F F F\nCOUNT 1 1 1 2147483647\nWIDTH 50\n"
                  "HEIGHT 1\nDATA ascii\n";
  for (int i = 0; i < 50; ++i) a += "1 2 3 0.5\n";
  expect_data_error([&] { lde::io::parse_pcd(a, "huge_d.pcd"); }, "huge_d.pcd", "DATA");
  // The bound is exact: n points of v one-character values need n·v·2 − 1 bytes.
  EXPECT_EQ(lde::io::parse_pcd("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nDATA ascii\n1 2 3\n4 5 6",
                               "tight.pcd").size(), 2u);
}

TEST(PcdMalformed, MissingFileIsIoError) {
  EXPECT_THROW(lde::io::read_pcd(kData / "does_not_exist.pcd"), lde::IoError);
}
