#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "lde/core/box.hpp"

namespace lde::core {

/// Area of the intersection of two convex polygons given counter-clockwise (Sutherland–Hodgman
/// clipping; exact up to floating point). Degenerate polygons give 0.
double convex_intersection_area(std::span<const Eigen::Vector2d> a,
                                std::span<const Eigen::Vector2d> b);

/// Area of the intersection of the BEV footprints of two boxes, m².
double bev_intersection_area(const Box3D& a, const Box3D& b);

/// Rotated BEV IoU in [0, 1]; 0 when the union is empty (degenerate boxes), never NaN.
double bev_iou(const Box3D& a, const Box3D& b);

/// 3-D IoU of upright boxes: BEV intersection × vertical overlap / union of volumes.
double iou_3d(const Box3D& a, const Box3D& b);

/// Row-major |a|×|b| matrix of BEV IoUs: out[i * b.size() + j] = bev_iou(a[i], b[j]).
std::vector<double> bev_iou_matrix(std::span<const Box3D> a, std::span<const Box3D> b);

/// Row-major |a|×|b| matrix of 3-D IoUs.
std::vector<double> iou_3d_matrix(std::span<const Box3D> a, std::span<const Box3D> b);

struct NmsOptions {
  double iou_threshold = 0.15;  // BEV IoU above which the lower-scored box is suppressed (OpenCOOD)
  std::size_t max_output = 0;   // keep at most this many (0: no limit)
};

/// Rotated NMS in BEV. Returns the indices of the kept boxes, highest score first. The result does
/// not depend on the input order: ties in score are broken by the box values.
[[nodiscard]] std::vector<std::size_t> rotated_nms(std::span<const Box3D> boxes,
                                                   std::span<const float> scores,
                                                   const NmsOptions& options = {});

}  // namespace lde::core
