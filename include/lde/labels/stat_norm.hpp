#pragma once
// Statistical normalisation (SN; Wang et al., "Train in Germany, Test in the USA: Making 3D Object
// Detectors Generalize", CVPR 2020, §4 and its code stat_norm/norm.py): the source domain's
// labelled objects are resized to the target domain's mean object size, and the LiDAR points inside
// each box are moved with it, so a detector fine-tuned on the normalised source data predicts
// target-sized boxes. `sn` in docs/methods.md.
//
// Per box b with size (l, w, h) and the mean size difference Δ = target mean − source mean:
//   l' = l + Δl, w' = w + Δw, h' = h + Δh  (SN's `single_scale` with ratio 1);
//   every point inside b (boundary included), expressed in b's frame, is scaled by
//   (l'/l, w'/w, h'/h) about the box's bottom centre, and the box keeps its bottom centre: SN works
//   in KITTI's camera frame where a box's location *is* its bottom centre, and scales the points
//   about it, so cars stay on the ground. (`keep_bottom = false` scales about the centre instead.)
//
// Overlapping boxes (ours; SN's code moves such a point once per box that holds it, duplicating
// it): a point inside several boxes moves with the one it is deepest inside — the smallest
// max(|x|/(l/2), |y|/(w/2), |z|/(h/2)) in box coordinates — ties to the lower box index; it is
// never duplicated or dropped, so the cloud keeps its size and order.

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"

namespace lde::labels {

struct StatNormOptions {
  /// Δ = target mean − source mean of the objects' length, width, height (m); the domain metadata
  /// SN takes from label statistics or car-sales data (SN Table 5).
  double delta_l_m = 0.0;
  double delta_w_m = 0.0;
  double delta_h_m = 0.0;
  /// true: scale about the bottom centre and keep the bottom on the ground (SN norm.py, whose box
  /// origin is KITTI's bottom centre); false: about the box centre.
  bool keep_bottom = true;
};

/// Throws ConfigError naming the field for a non-finite Δ.
void validate(const StatNormOptions& options);

/// Mean l, w, h (m) of a set of boxes, as SN's `stat.py` computes the per-domain statistics;
/// zeros for an empty set.
[[nodiscard]] Eigen::Vector3d mean_size_lwh(std::span<const core::Box3D> boxes);

struct StatNormResult {
  std::vector<core::Box3D> boxes;  // the resized boxes, in input order (same frame)
  core::PointCloud cloud;          // same points, same order; those inside a box moved
  /// For every point, the input box that moved it, or -1.
  std::vector<std::int32_t> point_box;
  std::size_t points_moved = 0;
  std::size_t points_in_several_boxes = 0;  // of those, points that were inside more than one box
  std::size_t points_non_finite = 0;        // NaN/Inf points: left as they are
};

/// Resizes `boxes` by Δ and moves the points of `cloud` inside them (both in the same frame,
/// normally the sensor frame; cloud N×4 float32 [x, y, z, i], intensity kept). Throws DataError
/// (field `boxes[i]`) for a box with a non-finite value or a size that is not > 0, or whose resized
/// size would not be > 0; ConfigError for bad options.
[[nodiscard]] StatNormResult normalize_sizes(std::span<const core::Box3D> boxes,
                                             const core::PointCloud& cloud,
                                             const StatNormOptions& options);

}  // namespace lde::labels
