#pragma once
// PCD (Point Cloud Library) files, versions 0.6/0.7: `ascii`, `binary` and `binary_compressed`
// (LZF) data; fields in any order, types F (float, size 4 or 8), U and I (size 1, 2, 4 or 8),
// COUNT ≥ 1. We read x, y, z (required, COUNT 1) and the intensity:
//   1. an `intensity` field (first element if COUNT > 1), times `intensity_scale`;
//   2. else a packed `rgb`/`rgba` field: red channel / 255 — the convention of Open3D-written files
//      such as OPV2V's, where OpenCDA stored the CARLA intensity as the red colour;
//   3. else 0.
// Points whose x, y, z or intensity is not finite (NaN padding of organised clouds) are dropped.
// The header is checked for consistency (WIDTH×HEIGHT = POINTS, one SIZE/TYPE/COUNT per field,
// data size vs the header); every defect is a DataError naming the file and the header key.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "lde/core/frame.hpp"

namespace lde::io {

enum class PcdEncoding { ascii, binary, binary_compressed };

struct PcdField {
  std::string name;
  int size = 4;     // bytes per element: 1, 2, 4, 8
  char type = 'F';  // F float, U unsigned, I signed
  int count = 1;    // elements per point
  bool operator==(const PcdField&) const = default;
};

struct PcdHeader {
  std::string version;  // "0.7", ... (empty if absent)
  std::vector<PcdField> fields;
  std::uint64_t width = 0;
  std::uint64_t height = 1;
  std::uint64_t points = 0;
  std::string viewpoint = "0 0 0 1 0 0 0";
  PcdEncoding encoding = PcdEncoding::ascii;

  /// Bytes of one point (Σ size·count).
  std::size_t point_bytes() const;
  /// Index of a field by name, or -1.
  int find(std::string_view name) const;
};

struct PcdReadOptions {
  double intensity_scale = 1.0;  // multiplies an `intensity` field (e.g. 1/255 for 0–255 data)
};

/// What a read found, besides the points.
struct PcdReadInfo {
  PcdHeader header;
  std::size_t dropped_non_finite = 0;  // points dropped for NaN/Inf coordinates or intensity
  enum class IntensitySource { field, rgb_red, none };
  IntensitySource intensity_source = IntensitySource::none;
};

/// Parses a header from the start of `bytes`; `data_offset` receives the offset of the data.
PcdHeader parse_pcd_header(std::string_view bytes, const std::string& source,
                           std::size_t* data_offset = nullptr);

/// Decodes a whole PCD file held in memory. `source` names it in errors.
core::PointCloud parse_pcd(std::string_view bytes, const std::string& source,
                           const PcdReadOptions& options = {}, PcdReadInfo* info = nullptr);

/// Reads a PCD file (IoError if it cannot be read, DataError if malformed).
core::PointCloud read_pcd(const std::filesystem::path& path, const PcdReadOptions& options = {},
                          PcdReadInfo* info = nullptr);

struct PcdWriteOptions {
  PcdEncoding encoding = PcdEncoding::binary;
  /// Also write a packed `rgb` field (F 4) with red = round(255·clamp(intensity, 0, 1)), green =
  /// blue = 0: what Open3D's legacy reader (and so OpenCOOD's `pcd_to_np`) takes the intensity from.
  bool rgb_intensity = false;
};

/// Encodes `cloud` as FIELDS x y z intensity [rgb], all F 4, WIDTH = N, HEIGHT = 1.
std::string encode_pcd(const core::PointCloud& cloud, const PcdWriteOptions& options = {});

/// Writes `cloud` to `path` atomically (temporary file + rename).
void write_pcd(const std::filesystem::path& path, const core::PointCloud& cloud,
               const PcdWriteOptions& options = {});

}  // namespace lde::io
