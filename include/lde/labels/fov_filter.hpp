#pragma once
// FoV-based pseudo-label filtering (paper §IV-C, docs/fov_filter.md): keep only the
// collaborative-perception boxes the learner can itself see.
//
//   1. sort by the distance d_i from the sensor to the box centre, ascending;
//   2. shrink l, w, h by ε_i = ε_min + (ε_max − ε_min)·e^{−λ d_i} (eq. 7), centre and yaw kept;
//   3. range: a box whose centre is beyond the learner's LiDAR range (or outside its horizontal
//      FoV) is not visible;
//   4. line of sight: rays from the sensor origin to the centre and the 8 corners of the shrunken
//      box; a ray is blocked by a closer accepted shrunken box (exact ray–oriented-box slab test)
//      or by an occupied 0.2 m voxel of the learner's own cloud (exact Amanatides–Woo traversal)
//      before it enters the shrunken box; ground points and points inside the target's own
//      unshrunken box grown by a margin do not occupy. Visible if at least one ray is unblocked;
//   5. non-occlusion: a box whose shrunken BEV footprint overlaps an accepted one is rejected;
//   6. survivors keep their original (unshrunken) box: the result lists input indices.
// Every rule can be switched off (ablations). A rejected box gets the first rule it fails, in the
// order range → line of sight → non-occlusion (the paper's order).

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string_view>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"

namespace lde::labels {

/// eq. (7) parameters.
struct ShrinkOptions {
  double eps_max = 0.95;      // ε_max, paper §IV-C
  double eps_min = 0.8;       // ε_min, paper §IV-C
  double lambda_per_m = 1.0;  // λ, 1/m, paper §IV-C
};

/// ε(d) of eq. (7) for a centre distance `distance_m` (m).
double shrink_factor(double distance_m, const ShrinkOptions& options = {});

struct FovFilterOptions {
  // --- the rules (each can be switched off for ablations) ------------------------------------
  bool shrink = true;         // eq. (7); off: ε = 1 everywhere
  bool range = true;          // centre within range_m and the horizontal FoV
  bool line_of_sight = true;  // step 4 (both blocker kinds below)
  bool los_boxes = true;      // step 4(a): closer accepted boxes block rays
  bool los_points = true;     // step 4(b): occupied voxels of the learner's cloud block rays
  bool non_occlusion = true;  // step 5: BEV overlap with an accepted box rejects

  ShrinkOptions eps;  // eq. (7)

  // --- the learner's sensor (set these from its LidarSpec: options_for_lidar) ----------------
  Eigen::Vector3d sensor_origin = Eigen::Vector3d::Zero();  // in the boxes'/cloud's frame, m
  double range_m = 120.0;                                   // LiDAR range, m (LidarSpec::range_m)
  double horizontal_fov_deg = 360.0;  // centred on +x of the sensor (LidarSpec)
  double mount_height_m = 1.9;        // sensor height above the ground, m (LidarSpec)

  // --- line of sight on the learner's cloud ---------------------------------------------------
  double voxel_size_m = 0.2;      // occupancy voxel, m (docs/fov_filter.md)
  double own_box_margin_m = 0.2;  // the target's own points: unshrunken box grown by this, m (§9)
  /// Ground rule: points lower than this above the ground plane z = origin_z − mount_height_m do
  /// not occupy (m; ours). 0.3 m is 6σ of the noisiest preset's range noise (dair, 0.05 m) and
  /// above kerbs (~0.15 m), yet below a car's body, so vehicles, walls and trees still block.
  double ground_clearance_m = 0.3;
  bool exclude_ground = true;  // false: ground points occupy too (diagnostics)
  /// Beam-gap fill (ours, docs/fov_filter.md): a return at range r occupies its voxel column over
  /// ±r·beam_gap_deg/2, so a surface sampled ring by ring is closed between the rings. 0 = off.
  double beam_gap_deg = 0.0;

  // --- non-occlusion --------------------------------------------------------------------------
  /// Shrunken BEV footprints overlap when their intersection area exceeds this (m²; ours: any
  /// overlap of positive area, with a floor against floating-point noise of touching boxes).
  double min_overlap_m2 = 1e-6;
};

/// Throws ConfigError naming the field of a bad value (ε outside (0, 1] or ε_min > ε_max, λ < 0,
/// voxel/range/mount height not > 0, margin/clearance/overlap < 0, FoV outside (0, 360], NaN).
void validate(const FovFilterOptions& options);

/// `base` with the sensor fields (range, horizontal FoV, mount height) taken from the learner's
/// LiDAR.
FovFilterOptions options_for_lidar(const core::LidarSpec& lidar, FovFilterOptions base = {});

/// Mean vertical angle between adjacent beams of a LiDAR, degrees ((max − min) / (beams − 1));
/// 0 for fewer than 2 beams. A value for `beam_gap_deg`.
double mean_beam_gap_deg(const core::LidarSpec& lidar);

enum class Verdict : std::uint8_t {
  kept,
  out_of_range,  // step 3
  not_visible,   // step 4: every ray blocked
  overlapping,   // step 5
};
std::string_view to_string(Verdict v);

/// What happened to one input box.
struct BoxVerdict {
  Verdict verdict = Verdict::kept;
  double distance_m = 0;                // d_i, sensor origin to box centre
  double shrink = 1;                    // ε_i (1 when shrinking is off)
  core::Box3D shrunken;                 // \hat b_i
  std::uint8_t rays_cast = 0;           // rays tested (stops at the first unblocked one)
  std::uint8_t rays_blocked_box = 0;    // of those, blocked by a closer accepted box
  std::uint8_t rays_blocked_point = 0;  // of those, blocked by an occupied voxel
  /// The accepted box (input index) it overlaps (overlapping), or -1.
  std::int64_t overlaps_with = -1;
};

struct FovFilterCounts {
  std::size_t input = 0;
  std::size_t kept = 0;
  std::size_t out_of_range = 0;
  std::size_t not_visible = 0;
  std::size_t overlapping = 0;
  FovFilterCounts& operator+=(const FovFilterCounts& o);
};

struct FovFilterResult {
  std::vector<std::size_t> kept;     // input indices of the survivors, ascending
  std::vector<BoxVerdict> verdicts;  // one per input box, in input order
  FovFilterCounts counts;
  // Use of the cloud (0 when the line of sight on points is off).
  std::size_t points_used = 0;        // points that occupy a voxel
  std::size_t points_non_finite = 0;  // NaN/Inf points: ignored
  std::size_t points_ground = 0;      // ground points: ignored
  std::size_t occupied_voxels = 0;
};

class VoxelOccupancy;

/// Buffers fov_filter reuses from frame to frame (the voxel occupancy and its point lists), so a
/// loop over frames does not allocate and page-fault megabytes per frame. Not thread-safe: one per
/// thread.
class FovFilterWorkspace {
 public:
  FovFilterWorkspace();
  ~FovFilterWorkspace();
  FovFilterWorkspace(const FovFilterWorkspace&) = delete;
  FovFilterWorkspace& operator=(const FovFilterWorkspace&) = delete;
  VoxelOccupancy& occupancy() { return *occupancy_; }

 private:
  std::unique_ptr<VoxelOccupancy> occupancy_;
};

/// Runs the filter. `boxes`: CP boxes in the learner's sensor frame
/// (docs/architecture.md#conventions); `cloud`: the learner's own scan in the same frame. Points
/// with a NaN/Inf coordinate are ignored (and counted in the result): they are "no return" markers
/// in organised clouds, not obstacles. Throws DataError (field `boxes[i]`) for a box with a
/// non-finite value or a size that is not > 0, ConfigError for bad options.
[[nodiscard]] FovFilterResult fov_filter(std::span<const core::Box3D> boxes,
                                         const core::PointCloud& cloud,
                                         const FovFilterOptions& options = {});
/// The same, with the buffers of `workspace` (same result).
[[nodiscard]] FovFilterResult fov_filter(std::span<const core::Box3D> boxes,
                                         const core::PointCloud& cloud,
                                         const FovFilterOptions& options,
                                         FovFilterWorkspace& workspace);

}  // namespace lde::labels
