#include "lde/io/pcd.hpp"

#include <lzf.h>

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fmt/format.h>
#include <limits>
#include <optional>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::io {

static_assert(std::endian::native == std::endian::little,
              "PCD binary data is read as little-endian; add byte swapping for this platform");

std::size_t PcdHeader::point_bytes() const {
  std::size_t n = 0;
  for (const auto& f : fields) n += static_cast<std::size_t>(f.size) * f.count;
  return n;
}

int PcdHeader::find(std::string_view name) const {
  for (std::size_t i = 0; i < fields.size(); ++i)
    if (fields[i].name == name) return static_cast<int>(i);
  return -1;
}

namespace {

std::vector<std::string_view> split_ws(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
    std::size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r') ++j;
    if (j > i) out.push_back(line.substr(i, j - i));
    i = j;
  }
  return out;
}

template <typename T>
std::optional<T> parse_number(std::string_view s) {
  T v{};
  const char* first = s.data();
  const char* last = s.data() + s.size();
  if constexpr (std::is_integral_v<T>) {
    if (first != last && *first == '+') ++first;
  }
  auto [ptr, ec] = std::from_chars(first, last, v);
  if (ec != std::errc() || ptr != last) return std::nullopt;
  return v;
}

std::uint64_t parse_count(std::string_view s, const std::string& source, const char* key) {
  auto v = parse_number<std::uint64_t>(s);
  if (!v) throw DataError(source, key, fmt::format("expected a non-negative integer, got '{}'", s));
  return *v;
}

bool valid_size(char type, int size) {
  if (type == 'F') return size == 4 || size == 8;
  if (type == 'U' || type == 'I') return size == 1 || size == 2 || size == 4 || size == 8;
  return false;
}

// Value of one element of a field at `p` (little-endian), as double.
double element_value(const unsigned char* p, const PcdField& f) {
  switch (f.type) {
    case 'F':
      if (f.size == 4) {
        float v;
        std::memcpy(&v, p, 4);
        return v;
      } else {
        double v;
        std::memcpy(&v, p, 8);
        return v;
      }
    case 'U':
      switch (f.size) {
        case 1: return *p;
        case 2: { std::uint16_t v; std::memcpy(&v, p, 2); return v; }
        case 4: { std::uint32_t v; std::memcpy(&v, p, 4); return v; }
        default: { std::uint64_t v; std::memcpy(&v, p, 8); return static_cast<double>(v); }
      }
    default:  // 'I'
      switch (f.size) {
        case 1: { std::int8_t v; std::memcpy(&v, p, 1); return v; }
        case 2: { std::int16_t v; std::memcpy(&v, p, 2); return v; }
        case 4: { std::int32_t v; std::memcpy(&v, p, 4); return v; }
        default: { std::int64_t v; std::memcpy(&v, p, 8); return static_cast<double>(v); }
      }
  }
}

// Converts one ascii token to the binary element of field `f` at `out`; false if unparseable or
// out of the type's range.
bool ascii_to_element(std::string_view tok, const PcdField& f, unsigned char* out) {
  if (f.type == 'F') {
    if (f.size == 4) {
      auto v = parse_number<float>(tok);
      if (!v) return false;
      std::memcpy(out, &*v, 4);
    } else {
      auto v = parse_number<double>(tok);
      if (!v) return false;
      std::memcpy(out, &*v, 8);
    }
    return true;
  }
  if (f.type == 'U') {
    auto v = parse_number<std::uint64_t>(tok);
    if (!v) return false;
    const std::uint64_t max = f.size == 8 ? std::numeric_limits<std::uint64_t>::max()
                                          : (std::uint64_t{1} << (8 * f.size)) - 1;
    if (*v > max) return false;
    std::memcpy(out, &*v, f.size);  // little-endian: the low bytes
    return true;
  }
  auto v = parse_number<std::int64_t>(tok);
  if (!v) return false;
  if (f.size < 8) {
    const std::int64_t hi = (std::int64_t{1} << (8 * f.size - 1)) - 1;
    if (*v > hi || *v < -hi - 1) return false;
  }
  std::memcpy(out, &*v, f.size);
  return true;
}

}  // namespace

PcdHeader parse_pcd_header(std::string_view bytes, const std::string& source,
                           std::size_t* data_offset) {
  PcdHeader h;
  std::optional<std::vector<std::string_view>> sizes, types, counts;
  bool have_fields = false, have_width = false, have_height = false, have_points = false,
       have_data = false;
  std::size_t pos = 0;
  std::vector<std::string> seen;
  while (pos < bytes.size()) {
    std::size_t eol = bytes.find('\n', pos);
    const bool last_line = eol == std::string_view::npos;
    if (last_line) eol = bytes.size();
    const std::string_view line = bytes.substr(pos, eol - pos);
    pos = last_line ? bytes.size() : eol + 1;
    auto tok = split_ws(line);
    if (tok.empty() || tok[0].front() == '#') continue;
    const std::string key(tok[0]);
    const std::vector<std::string_view> vals(tok.begin() + 1, tok.end());
    const std::string canonical = key == "COLUMNS" ? "FIELDS" : key;
    if (std::find(seen.begin(), seen.end(), canonical) != seen.end())
      throw DataError(source, key, "header key given twice");
    seen.push_back(canonical);
    if (canonical == "VERSION") {
      if (vals.size() != 1) throw DataError(source, key, "expected one value");
      h.version = std::string(vals[0]);
    } else if (canonical == "FIELDS") {
      if (vals.empty()) throw DataError(source, key, "no field names");
      for (auto v : vals) h.fields.push_back({std::string(v), 4, 'F', 1});
      have_fields = true;
    } else if (key == "SIZE") {
      sizes = vals;
    } else if (key == "TYPE") {
      types = vals;
    } else if (key == "COUNT") {
      counts = vals;
    } else if (key == "WIDTH") {
      if (vals.size() != 1) throw DataError(source, key, "expected one value");
      h.width = parse_count(vals[0], source, "WIDTH");
      have_width = true;
    } else if (key == "HEIGHT") {
      if (vals.size() != 1) throw DataError(source, key, "expected one value");
      h.height = parse_count(vals[0], source, "HEIGHT");
      have_height = true;
    } else if (key == "VIEWPOINT") {
      if (vals.size() != 7) throw DataError(source, key, "expected 7 values (tx ty tz qw qx qy qz)");
      for (auto v : vals)
        if (!parse_number<double>(v)) throw DataError(source, key, fmt::format("bad number '{}'", v));
      h.viewpoint.clear();
      for (std::size_t i = 0; i < vals.size(); ++i) {
        if (i) h.viewpoint.push_back(' ');
        h.viewpoint.append(vals[i]);
      }
    } else if (key == "POINTS") {
      if (vals.size() != 1) throw DataError(source, key, "expected one value");
      h.points = parse_count(vals[0], source, "POINTS");
      have_points = true;
    } else if (key == "DATA") {
      if (vals.size() != 1) throw DataError(source, key, "expected ascii, binary or binary_compressed");
      if (vals[0] == "ascii") h.encoding = PcdEncoding::ascii;
      else if (vals[0] == "binary") h.encoding = PcdEncoding::binary;
      else if (vals[0] == "binary_compressed") h.encoding = PcdEncoding::binary_compressed;
      else throw DataError(source, key, fmt::format("unknown data encoding '{}'", vals[0]));
      have_data = true;
      break;  // the data follows this line
    } else {
      throw DataError(source, key, "unknown header key (is this a PCD file?)");
    }
  }
  if (!have_data) throw DataError(source, "DATA", "missing (header not terminated by a DATA line)");
  if (!have_fields) throw DataError(source, "FIELDS", "missing");
  const std::size_t nf = h.fields.size();
  auto check_len = [&](const std::optional<std::vector<std::string_view>>& v, const char* key,
                       bool required) {
    if (!v) {
      if (required) throw DataError(source, key, "missing");
      return;
    }
    if (v->size() != nf)
      throw DataError(source, key, fmt::format("{} values for {} fields", v->size(), nf));
  };
  check_len(sizes, "SIZE", true);
  check_len(types, "TYPE", true);
  check_len(counts, "COUNT", false);
  for (std::size_t i = 0; i < nf; ++i) {
    PcdField& f = h.fields[i];
    auto sz = parse_number<int>((*sizes)[i]);
    if (!sz) throw DataError(source, "SIZE", fmt::format("bad size '{}'", (*sizes)[i]));
    f.size = *sz;
    if ((*types)[i].size() != 1)
      throw DataError(source, "TYPE", fmt::format("bad type '{}' (F, U or I)", (*types)[i]));
    f.type = (*types)[i][0];
    if (f.type != 'F' && f.type != 'U' && f.type != 'I')
      throw DataError(source, "TYPE", fmt::format("bad type '{}' (F, U or I)", (*types)[i]));
    if (!valid_size(f.type, f.size))
      throw DataError(source, "SIZE",
                      fmt::format("field '{}': size {} is not valid for type {}", f.name, f.size, f.type));
    if (counts) {
      auto c = parse_number<int>((*counts)[i]);
      if (!c || *c < 1) throw DataError(source, "COUNT", fmt::format("bad count '{}'", (*counts)[i]));
      f.count = *c;
    }
  }
  for (std::size_t i = 0; i < nf; ++i)
    for (std::size_t j = i + 1; j < nf; ++j)
      if (h.fields[i].name == h.fields[j].name && h.fields[i].name != "_")
        throw DataError(source, "FIELDS", fmt::format("field '{}' given twice", h.fields[i].name));
  if (!have_width) throw DataError(source, "WIDTH", "missing");
  if (!have_height) throw DataError(source, "HEIGHT", "missing");
  const std::uint64_t wh = h.width * h.height;
  if (h.height != 0 && wh / h.height != h.width) throw DataError(source, "WIDTH", "WIDTH×HEIGHT overflows");
  if (have_points && h.points != wh)
    throw DataError(source, "POINTS",
                    fmt::format("WIDTH×HEIGHT = {}×{} = {} but POINTS = {}", h.width, h.height, wh,
                                h.points));
  h.points = wh;
  for (const char* axis : {"x", "y", "z"}) {
    const int i = h.find(axis);
    if (i < 0) throw DataError(source, "FIELDS", fmt::format("no '{}' field", axis));
    if (h.fields[i].count != 1)
      throw DataError(source, "COUNT", fmt::format("field '{}' must have COUNT 1", axis));
  }
  if (data_offset) *data_offset = pos;
  return h;
}

core::PointCloud parse_pcd(std::string_view bytes, const std::string& source,
                           const PcdReadOptions& options, PcdReadInfo* info) {
  std::size_t offset = 0;
  PcdHeader h = parse_pcd_header(bytes, source, &offset);
  const std::string_view data = bytes.substr(offset);
  const std::size_t point_bytes = h.point_bytes();
  const std::size_t n = h.points;
  if (n > 0 && point_bytes > std::numeric_limits<std::size_t>::max() / n)
    throw DataError(source, "POINTS", "data size overflows");
  const std::size_t total = n * point_bytes;

  // Field byte offsets within a point (row-major) or within the column block (column-major).
  std::vector<std::size_t> field_offset(h.fields.size());
  {
    std::size_t o = 0;
    for (std::size_t i = 0; i < h.fields.size(); ++i) {
      field_offset[i] = o;
      o += static_cast<std::size_t>(h.fields[i].size) * h.fields[i].count;
    }
  }

  std::vector<unsigned char> buffer;  // decoded data (ascii, compressed) or empty (binary: in place)
  const unsigned char* base = nullptr;
  bool column_major = false;
  switch (h.encoding) {
    case PcdEncoding::binary:
      if (data.size() < total)
        throw DataError(source, "DATA",
                        fmt::format("truncated binary data: {} bytes for {} points of {} bytes ({} expected)",
                                    data.size(), n, point_bytes, total));
      if (data.size() > total)
        log().debug("{}: {} bytes after the binary data ignored", source, data.size() - total);
      base = reinterpret_cast<const unsigned char*>(data.data());
      break;
    case PcdEncoding::binary_compressed: {
      if (data.size() < 8) {
        if (n == 0) break;
        throw DataError(source, "DATA", "truncated binary_compressed data: no size words");
      }
      std::uint32_t compressed = 0, uncompressed = 0;
      std::memcpy(&compressed, data.data(), 4);
      std::memcpy(&uncompressed, data.data() + 4, 4);
      if (uncompressed != total)
        throw DataError(source, "DATA",
                        fmt::format("uncompressed size {} does not match the header ({} points × {} bytes = {})",
                                    uncompressed, n, point_bytes, total));
      if (compressed > data.size() - 8)
        throw DataError(source, "DATA",
                        fmt::format("truncated binary_compressed data: {} of {} compressed bytes",
                                    data.size() - 8, compressed));
      if (total == 0) break;
      // LZF expands at most ~88× (a 3-byte back-reference yields ≤ 264 bytes): a header that
      // promises more is corrupt, and must not make us allocate it.
      constexpr std::size_t kMaxLzfRatio = 128;
      if (total / kMaxLzfRatio > compressed)
        throw DataError(source, "DATA",
                        fmt::format("{} compressed bytes cannot hold {} points of {} bytes", compressed, n,
                                    point_bytes));
      buffer.resize(total);
      const unsigned got = lzf_decompress(data.data() + 8, compressed, buffer.data(),
                                          static_cast<unsigned>(total));
      if (got != total)
        throw DataError(source, "DATA",
                        fmt::format("LZF decompression failed ({} of {} bytes)", got, total));
      base = buffer.data();
      column_major = true;
      break;
    }
    case PcdEncoding::ascii: {
      // Every value takes at least one character plus a separator (the last one may lack its
      // newline): n·values ≤ (bytes + 1) / 2. Checked per value, not per point: a huge COUNT
      // would otherwise make us allocate n × COUNT elements for a few bytes of data.
      std::size_t values_per_point = 0;
      for (const auto& f : h.fields) values_per_point += f.count;
      if (n > 0 && values_per_point > (data.size() + 1) / 2 / n)
        throw DataError(source, "DATA",
                        fmt::format("truncated ascii data: {} bytes cannot hold {} points of {} values",
                                    data.size(), n, values_per_point));
      buffer.resize(total);
      std::size_t pos = 0, line_no = 0, point = 0;
      while (pos < data.size()) {
        std::size_t eol = data.find('\n', pos);
        if (eol == std::string_view::npos) eol = data.size();
        const std::string_view line = data.substr(pos, eol - pos);
        pos = eol + 1;
        ++line_no;
        auto tok = split_ws(line);
        if (tok.empty()) continue;
        if (point >= n)
          throw DataError(source, "DATA", fmt::format("more than POINTS = {} lines of ascii data", n));
        if (tok.size() != values_per_point)
          throw DataError(source, "DATA",
                          fmt::format("ascii data line {}: {} values, expected {}", line_no,
                                      tok.size(), values_per_point));
        unsigned char* row = buffer.data() + point * point_bytes;
        std::size_t t = 0;
        for (std::size_t fi = 0; fi < h.fields.size(); ++fi) {
          const PcdField& f = h.fields[fi];
          for (int k = 0; k < f.count; ++k, ++t) {
            if (!ascii_to_element(tok[t], f, row + field_offset[fi] + k * f.size))
              throw DataError(source, "DATA",
                              fmt::format("ascii data line {}: field '{}': bad {}{} value '{}'",
                                          line_no, f.name, f.type, f.size, tok[t]));
          }
        }
        ++point;
      }
      if (point < n)
        throw DataError(source, "DATA",
                        fmt::format("truncated ascii data: {} of {} points", point, n));
      base = buffer.data();
      break;
    }
  }

  auto element = [&](std::size_t fi, std::size_t i) -> const unsigned char* {
    const PcdField& f = h.fields[fi];
    if (column_major) return base + field_offset[fi] * n + i * static_cast<std::size_t>(f.size) * f.count;
    return base + i * point_bytes + field_offset[fi];
  };

  const int fx = h.find("x"), fy = h.find("y"), fz = h.find("z");
  const int fint = h.find("intensity");
  int frgb = fint < 0 ? h.find("rgb") : -1;
  if (fint < 0 && frgb < 0) frgb = h.find("rgba");
  PcdReadInfo local;
  local.intensity_source = fint >= 0   ? PcdReadInfo::IntensitySource::field
                           : frgb >= 0 ? PcdReadInfo::IntensitySource::rgb_red
                                       : PcdReadInfo::IntensitySource::none;
  if (frgb >= 0 && h.fields[frgb].size != 4)
    throw DataError(source, "SIZE", fmt::format("packed colour field '{}' must have size 4",
                                                h.fields[frgb].name));

  core::PointCloud cloud;
  cloud.xyzi.reserve(4 * n);
  for (std::size_t i = 0; i < n; ++i) {
    const float x = static_cast<float>(element_value(element(fx, i), h.fields[fx]));
    const float y = static_cast<float>(element_value(element(fy, i), h.fields[fy]));
    const float z = static_cast<float>(element_value(element(fz, i), h.fields[fz]));
    float intensity = 0.0f;
    if (fint >= 0) {
      intensity = static_cast<float>(element_value(element(fint, i), h.fields[fint]) *
                                     options.intensity_scale);
    } else if (frgb >= 0) {
      std::uint32_t bits;
      std::memcpy(&bits, element(frgb, i), 4);
      intensity = static_cast<float>((bits >> 16) & 0xFFu) / 255.0f;
    }
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z) || !std::isfinite(intensity)) {
      ++local.dropped_non_finite;
      continue;
    }
    cloud.push_back(x, y, z, intensity);
  }
  if (local.dropped_non_finite > 0)
    log().debug("{}: dropped {} points with non-finite values", source, local.dropped_non_finite);
  if (info) {
    local.header = std::move(h);
    *info = std::move(local);
  }
  return cloud;
}

core::PointCloud read_pcd(const std::filesystem::path& path, const PcdReadOptions& options,
                          PcdReadInfo* info) {
  const std::string bytes = read_file(path);
  return parse_pcd(bytes, path.string(), options, info);
}

std::string encode_pcd(const core::PointCloud& cloud, const PcdWriteOptions& options) {
  const std::size_t n = cloud.size();
  const bool rgb = options.rgb_intensity;
  const int nf = rgb ? 5 : 4;
  std::string out;
  out += "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n";
  out += rgb ? "FIELDS x y z intensity rgb\nSIZE 4 4 4 4 4\nTYPE F F F F F\nCOUNT 1 1 1 1 1\n"
             : "FIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n";
  out += fmt::format("WIDTH {}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\n", n, n);
  auto packed_rgb = [](float intensity) {
    const float c = std::clamp(std::isfinite(intensity) ? intensity : 0.0f, 0.0f, 1.0f);
    const std::uint32_t red = static_cast<std::uint32_t>(std::lround(c * 255.0f));
    return std::bit_cast<float>(red << 16);
  };
  const float* p = cloud.data();
  switch (options.encoding) {
    case PcdEncoding::ascii: {
      out += "DATA ascii\n";
      for (std::size_t i = 0; i < n; ++i) {
        const float* q = p + 4 * i;
        // fmt's "{}" prints the shortest text that reads back to the same float.
        fmt::format_to(std::back_inserter(out), "{} {} {} {}", q[0], q[1], q[2], q[3]);
        if (rgb) fmt::format_to(std::back_inserter(out), " {}", packed_rgb(q[3]));
        out += '\n';
      }
      break;
    }
    case PcdEncoding::binary: {
      out += "DATA binary\n";
      const std::size_t start = out.size();
      out.resize(start + n * nf * 4);
      char* dst = out.data() + start;
      for (std::size_t i = 0; i < n; ++i) {
        std::memcpy(dst, p + 4 * i, 16);
        dst += 16;
        if (rgb) {
          const float c = packed_rgb(p[4 * i + 3]);
          std::memcpy(dst, &c, 4);
          dst += 4;
        }
      }
      break;
    }
    case PcdEncoding::binary_compressed: {
      out += "DATA binary_compressed\n";
      // Column-major: all x, then all y, ... (PCL's layout for compressed data).
      std::vector<float> columns(n * nf);
      for (std::size_t i = 0; i < n; ++i) {
        for (int k = 0; k < 4; ++k) columns[k * n + i] = p[4 * i + k];
        if (rgb) columns[4 * n + i] = packed_rgb(p[4 * i + 3]);
      }
      const std::uint32_t raw = static_cast<std::uint32_t>(columns.size() * 4);
      std::vector<unsigned char> packed(raw + raw / 16 + 64);
      std::uint32_t compressed = 0;
      if (raw > 0) {
        compressed = lzf_compress(columns.data(), raw, packed.data(), static_cast<unsigned>(packed.size()));
        if (compressed == 0) throw Error("PCD: LZF compression failed");
      }
      char words[8];
      std::memcpy(words, &compressed, 4);
      std::memcpy(words + 4, &raw, 4);
      out.append(words, 8);
      out.append(reinterpret_cast<const char*>(packed.data()), compressed);
      break;
    }
  }
  return out;
}

void write_pcd(const std::filesystem::path& path, const core::PointCloud& cloud,
               const PcdWriteOptions& options) {
  write_file_atomic(path, std::string_view(encode_pcd(cloud, options)));
}

}  // namespace lde::io
