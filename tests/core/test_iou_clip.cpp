// The allocation-free clipping path (<= 16 output vertices) and the general path must agree with
// closed-form areas.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "lde/core/iou.hpp"

namespace lde::core {
namespace {

std::vector<Eigen::Vector2d> regular_polygon(int n, double r, double phase, double cx = 0,
                                             double cy = 0) {
  std::vector<Eigen::Vector2d> p;
  for (int i = 0; i < n; ++i) {
    const double a = phase + 2 * std::numbers::pi * i / n;
    p.emplace_back(cx + r * std::cos(a), cy + r * std::sin(a));
  }
  return p;
}

double regular_area(int n, double r) {
  return 0.5 * n * r * r * std::sin(2 * std::numbers::pi / n);
}

TEST(ConvexClip, SelfIntersectionIsTheAreaOnBothPaths) {
  for (int n : {3, 5, 8, 12, 40}) {  // 8 + 8 = 16 stays on the stack; 12 + 12 and 40 + 40 do not
    const auto p = regular_polygon(n, 2.5, 0.3);
    EXPECT_NEAR(convex_intersection_area(p, p), regular_area(n, 2.5), 1e-9) << n;
  }
}

TEST(ConvexClip, ContainedPolygonGivesTheSmallerArea) {
  const auto big = regular_polygon(40, 10.0, 0.0);
  const auto small = regular_polygon(12, 1.0, 0.7, 2.0, -1.5);
  EXPECT_NEAR(convex_intersection_area(big, small), regular_area(12, 1.0), 1e-9);
  EXPECT_NEAR(convex_intersection_area(small, big), regular_area(12, 1.0), 1e-9);
}

TEST(ConvexClip, HalfOverlapOfSquares) {
  // Axis-aligned 2×2 squares offset by 1 along x: overlap 1×2.
  const std::vector<Eigen::Vector2d> a{{-1, -1}, {1, -1}, {1, 1}, {-1, 1}};
  const std::vector<Eigen::Vector2d> b{{0, -1}, {2, -1}, {2, 1}, {0, 1}};
  EXPECT_NEAR(convex_intersection_area(a, b), 2.0, 1e-12);
  EXPECT_NEAR(bev_iou({0, 0, 0, 2, 2, 1, 0}, {1, 0, 0, 2, 2, 1, 0}), 2.0 / 6.0, 1e-12);
  // The matrix uses the same fast path as the scalar IoU.
  const std::vector<Box3D> boxes{
      {0, 0, 0, 2, 2, 1, 0}, {1, 0, 0, 2, 2, 1, 0.4}, {0, 0, 0, 0, 2, 1, 0}};
  const auto m = bev_iou_matrix(boxes, boxes);
  for (std::size_t i = 0; i < 3; ++i)
    for (std::size_t j = 0; j < 3; ++j) EXPECT_DOUBLE_EQ(m[i * 3 + j], bev_iou(boxes[i], boxes[j]));
  EXPECT_EQ(m[8], 0.0);  // degenerate box: 0, not NaN
}

}  // namespace
}  // namespace lde::core
