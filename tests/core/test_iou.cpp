#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <numeric>
#include <random>

#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"

using lde::core::Box3D;

namespace {

constexpr double kPi = std::numbers::pi;

// Monte-Carlo-free reference: area of intersection by fine grid sampling (polygon reference for
// the differential test below).
double grid_intersection(const Box3D& a, const Box3D& b, double step) {
  const double r = std::max(std::hypot(a.l, a.w), std::hypot(b.l, b.w));
  const double x0 = std::min(a.x, b.x) - r, x1 = std::max(a.x, b.x) + r;
  const double y0 = std::min(a.y, b.y) - r, y1 = std::max(a.y, b.y) + r;
  double area = 0;
  for (double x = x0 + step / 2; x < x1; x += step)
    for (double y = y0 + step / 2; y < y1; y += step)
      if (a.contains_bev(x, y) && b.contains_bev(x, y)) area += step * step;
  return area;
}

TEST(BevIou, IdenticalBoxesGiveOne) {
  const Box3D b{3.2, -1.7, 0.4, 4.4, 1.85, 1.5, 0.37};
  EXPECT_NEAR(lde::core::bev_iou(b, b), 1.0, 1e-12);
  EXPECT_NEAR(lde::core::iou_3d(b, b), 1.0, 1e-12);
}

TEST(BevIou, DisjointBoxesGiveZero) {
  const Box3D a{0, 0, 0, 4, 2, 1.5, 0.3};
  const Box3D b{10, 3, 0, 4, 2, 1.5, -1.1};
  EXPECT_EQ(lde::core::bev_iou(a, b), 0.0);
}

TEST(BevIou, UnitSquaresAt45DegreesMatchClosedForm) {
  // A unit square and the same square rotated by 45° about the same centre intersect in a regular
  // octagon of area 2(√2 − 1); IoU = A / (2 − A).
  const Box3D a{0, 0, 0, 1, 1, 1, 0};
  const Box3D b{0, 0, 0, 1, 1, 1, kPi / 4};
  const double inter = 2 * (std::sqrt(2.0) - 1);
  EXPECT_NEAR(lde::core::bev_intersection_area(a, b), inter, 1e-12);
  EXPECT_NEAR(lde::core::bev_iou(a, b), inter / (2 - inter), 1e-12);
}

TEST(BevIou, TranslatedAxisAlignedBoxes) {
  const Box3D a{0, 0, 0, 4, 2, 1, 0};
  const Box3D b{1, 0.5, 0, 4, 2, 1, 0};
  // Overlap 3 × 1.5 = 4.5; union 8 + 8 − 4.5.
  EXPECT_NEAR(lde::core::bev_iou(a, b), 4.5 / 11.5, 1e-12);
}

TEST(BevIou, NonSymmetricYawAgreesWithGridReference) {
  const Box3D a{1.0, 0.5, 0, 4.6, 1.9, 1.6, 0.37};
  const Box3D b{1.8, 0.1, 0, 4.2, 1.8, 1.5, -0.81};
  const double exact = lde::core::bev_intersection_area(a, b);
  EXPECT_NEAR(exact, grid_intersection(a, b, 0.004), 2e-3);
  EXPECT_GT(exact, 0.5);
  // Symmetric in its arguments.
  EXPECT_NEAR(lde::core::bev_iou(a, b), lde::core::bev_iou(b, a), 1e-12);
}

TEST(BevIou, RandomPairsAgreeWithGridReference) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> pos(-1.5, 1.5), size(0.5, 4), yaw(-kPi, kPi);
  for (int t = 0; t < 25; ++t) {
    const Box3D a{pos(rng), pos(rng), 0, size(rng), size(rng), 1, yaw(rng)};
    const Box3D b{pos(rng), pos(rng), 0, size(rng), size(rng), 1, yaw(rng)};
    EXPECT_NEAR(lde::core::bev_intersection_area(a, b), grid_intersection(a, b, 0.01), 0.02)
        << "pair " << t;
  }
}

TEST(BevIou, BoxesTouchingAtAnEdge) {
  const Box3D a{0, 0, 0, 2, 2, 1, 0};
  const Box3D b{2, 0, 0, 2, 2, 1, 0};
  EXPECT_NEAR(lde::core::bev_iou(a, b), 0.0, 1e-12);
  const Box3D c{0, 2, 0, 2, 2, 1, kPi / 2};  // rotated, sharing the edge y = 1
  EXPECT_NEAR(lde::core::bev_iou(a, c), 0.0, 1e-12);
}

TEST(BevIou, DegenerateBoxesGiveZeroNotNan) {
  const Box3D zero{0, 0, 0, 0, 0, 0, 0.2};
  const Box3D flat{0, 0, 0, 4, 0, 1, 0.2};
  const Box3D b{0, 0, 0, 4, 2, 1, 0.2};
  for (const auto& d : {zero, flat}) {
    const double iou = lde::core::bev_iou(d, b);
    EXPECT_FALSE(std::isnan(iou));
    EXPECT_EQ(iou, 0.0);
    EXPECT_EQ(lde::core::bev_iou(d, d), 0.0);
    EXPECT_FALSE(std::isnan(lde::core::iou_3d(d, b)));
  }
}

TEST(Iou3d, VerticalOverlapScalesBevIntersection) {
  const Box3D a{0, 0, 0.0, 4, 2, 2, 0.1};
  const Box3D b{0, 0, 1.0, 4, 2, 2, 0.1};  // half the height overlaps
  // inter = 8 × 1 = 8; union = 16 + 16 − 8.
  EXPECT_NEAR(lde::core::iou_3d(a, b), 8.0 / 24.0, 1e-12);
  const Box3D c{0, 0, 5.0, 4, 2, 2, 0.1};
  EXPECT_EQ(lde::core::iou_3d(a, c), 0.0);
}

TEST(IouMatrix, MatchesPairwise) {
  std::vector<Box3D> a{{0, 0, 0, 4, 2, 1, 0.2}, {5, 5, 0, 4, 2, 1, -0.4}};
  std::vector<Box3D> b{{0.5, 0, 0, 4, 2, 1, 0.1}, {5, 4, 0, 3, 2, 1, 1.0}, {50, 0, 0, 1, 1, 1, 0}};
  const auto m = lde::core::bev_iou_matrix(a, b);
  ASSERT_EQ(m.size(), 6u);
  for (std::size_t i = 0; i < a.size(); ++i)
    for (std::size_t j = 0; j < b.size(); ++j)
      EXPECT_DOUBLE_EQ(m[i * b.size() + j], lde::core::bev_iou(a[i], b[j]));
  const auto m3 = lde::core::iou_3d_matrix(a, b);
  EXPECT_DOUBLE_EQ(m3[0], lde::core::iou_3d(a[0], b[0]));
}

TEST(Nms, SuppressesOverlapsAndKeepsBestFirst) {
  std::vector<Box3D> boxes{{0, 0, 0, 4, 2, 1, 0},
                           {0.2, 0, 0, 4, 2, 1, 0.05},
                           {10, 0, 0, 4, 2, 1, 0},
                           {10.1, 0.1, 0, 4, 2, 1, 0}};
  std::vector<float> scores{0.6f, 0.9f, 0.3f, 0.8f};
  const auto kept = lde::core::rotated_nms(boxes, scores, {.iou_threshold = 0.15});
  EXPECT_EQ(kept, (std::vector<std::size_t>{1, 3}));
}

TEST(Nms, IndependentOfInputOrder) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> pos(-10, 10), yaw(-kPi, kPi);
  std::uniform_int_distribution<int> score_level(0, 5);  // many ties on purpose
  std::vector<Box3D> boxes;
  std::vector<float> scores;
  for (int i = 0; i < 60; ++i) {
    boxes.push_back({pos(rng), pos(rng), 0, 4.2, 1.8, 1.5, yaw(rng)});
    scores.push_back(0.1f * score_level(rng));
  }
  auto kept_boxes = [&](const std::vector<Box3D>& b, const std::vector<float>& s) {
    std::vector<Box3D> out;
    for (auto i : lde::core::rotated_nms(b, s, {.iou_threshold = 0.1})) out.push_back(b[i]);
    return out;
  };
  const auto reference = kept_boxes(boxes, scores);
  std::vector<std::size_t> perm(boxes.size());
  std::iota(perm.begin(), perm.end(), 0);
  for (int trial = 0; trial < 5; ++trial) {
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<Box3D> pb;
    std::vector<float> ps;
    for (auto i : perm) {
      pb.push_back(boxes[i]);
      ps.push_back(scores[i]);
    }
    EXPECT_EQ(kept_boxes(pb, ps), reference) << "trial " << trial;
  }
}

TEST(Nms, EmptyAndMismatchedInputs) {
  EXPECT_TRUE(lde::core::rotated_nms({}, {}).empty());
  std::vector<Box3D> one{{0, 0, 0, 1, 1, 1, 0}};
  std::vector<float> none;
  EXPECT_THROW((void)lde::core::rotated_nms(one, none), lde::Error);
}

TEST(Box, CornersAndTransform) {
  const Box3D b{1, 2, 0.5, 4, 2, 1, kPi / 2};
  const auto c = b.corners();
  // Heading +y: front-left corner is at (x − w/2, y + l/2).
  EXPECT_NEAR(c[0].x(), 0.0, 1e-12);
  EXPECT_NEAR(c[0].y(), 4.0, 1e-12);
  EXPECT_NEAR(c[0].z(), 0.0, 1e-12);
  EXPECT_NEAR(c[4].z(), 1.0, 1e-12);
  const auto T = lde::core::make_pose(10, 0, 0, 0, 0, kPi / 2);
  const Box3D t = b.transformed(T);
  EXPECT_NEAR(t.x, 8.0, 1e-12);
  EXPECT_NEAR(t.y, 1.0, 1e-12);
  EXPECT_NEAR(t.yaw, -kPi, 1e-12);  // π wraps to −π
  EXPECT_NEAR(lde::core::normalize_angle(3 * kPi + 0.1), -kPi + 0.1, 1e-12);
  EXPECT_TRUE(b.contains({1.4, 3.9, 0.9}));
  EXPECT_FALSE(b.contains({2.1, 2.0, 0.5}));
}

}  // namespace
