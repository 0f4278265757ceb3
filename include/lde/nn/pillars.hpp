#pragma once
// Pillarization in plain C++ (docs/detector.md#pointpillars): points -> pillars with the 10
// decorations, multi-threaded, no torch op per point. The BEV grid
// (docs/architecture.md#conventions): row j along y, column k along x; cell (j, k) has centre
// (x_min + (k+½)·res, y_min + (j+½)·res).

#include <cstdint>
#include <span>
#include <vector>

#include "lde/core/frame.hpp"
#include "lde/nn/config.hpp"

namespace lde::nn {

/// The pillar grid of one frame. `range` is the requested range enlarged (x_max, y_max) so that
/// H and W are multiples of the backbone's size multiple.
struct BevGrid {
  core::BevRange range;  // learner sensor frame, metres
  double res_m = 0.4;    // pillar edge
  int H = 0;             // rows (along y)
  int W = 0;             // columns (along x)

  /// The grid covering `range` at `res_m`, with H and W rounded up to multiples of `multiple`.
  /// Throws ConfigError for an empty range or res <= 0.
  static BevGrid make(const core::BevRange& range, double res_m, int multiple = 1);
  /// The backbone output grid: cells `stride` times larger, same origin.
  BevGrid downsampled(int stride) const;
  double cell_center_x(int k) const { return range.x_min + (k + 0.5) * res_m; }
  double cell_center_y(int j) const { return range.y_min + (j + 0.5) * res_m; }
  bool operator==(const BevGrid&) const = default;
};

/// The pillar grid a config uses for a detection range.
BevGrid pillar_grid(const core::BevRange& range, const DetectorConfig& config);

/// Number of decorations per point: x, y, z, intensity, offsets to the pillar's point mean (3),
/// offsets to the pillar's centre (3; z relative to the middle of [z_min, z_max)).
inline constexpr int kPointFeatures = 10;

/// What pillarization dropped.
struct PillarStats {
  std::int64_t input_points = 0;
  std::int64_t out_of_range = 0;     // outside the grid or [z_min, z_max)
  std::int64_t non_finite = 0;       // NaN/Inf coordinates or intensity
  std::int64_t pillar_full = 0;      // beyond max_points_per_pillar in their pillar
  std::int64_t pillars_dropped = 0;  // pillars beyond max_pillars
  std::int64_t points_in_dropped_pillars = 0;
};

/// The pillars of one frame, points grouped by pillar (the points of pillar p are contiguous, in
/// input order, and pillars are numbered in order of their first point).
struct Pillars {
  BevGrid grid;
  std::vector<float> point_features;       // N×10 float32, see kPointFeatures
  std::vector<std::int32_t> point_pillar;  // N: pillar index of each kept point, non-decreasing
  std::vector<std::int32_t> pillar_cell;   // P×2: (row j, column k) of each pillar
  std::vector<std::int32_t> pillar_points; // P: points kept in each pillar (1..max_points)
  PillarStats stats;

  std::size_t num_points() const { return point_pillar.size(); }
  std::size_t num_pillars() const { return pillar_points.size(); }
};

/// Pillarizes an N×4 [x, y, z, intensity] cloud (sensor frame). Keeps, per pillar, its first
/// max_points_per_pillar points (input order) and, per frame, the first max_pillars pillars
/// (order of first point); drops non-finite points. Logs what it dropped at debug level.
Pillars pillarize(std::span<const float> xyzi, const BevGrid& grid, const PillarOptions& options);
inline Pillars pillarize(const core::PointCloud& cloud, const BevGrid& grid,
                         const PillarOptions& options) {
  return pillarize(cloud.span(), grid, options);
}

}  // namespace lde::nn
