#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <numeric>
#include <random>
#include <vector>

#include "lde/core/error.hpp"
#include "lde/labels/fov_filter.hpp"
#include "lde/labels/geometry.hpp"

namespace lde::labels {
namespace {

using core::Box3D;
using core::PointCloud;

constexpr double kMount = 1.7;       // sensor above the ground, m (v2xsim preset)
constexpr double kGround = -kMount;  // ground plane z in the sensor frame

// A car standing on the ground at (x, y) with heading yaw.
Box3D car(double x, double y, double yaw = 0.3) {
  return {x, y, kGround + 0.8, 4.5, 1.9, 1.6, yaw};
}

FovFilterOptions opts() {
  FovFilterOptions o;
  o.mount_height_m = kMount;
  o.range_m = 70.0;
  return o;
}

// A vertical wall of points at x = x0, y ∈ [y0, y1], z from the ground up to z1, spacing 0.1 m.
void add_wall(PointCloud& c, double x0, double y0, double y1, double z1) {
  for (double y = y0; y <= y1; y += 0.1)
    for (double z = kGround; z <= z1; z += 0.1) c.push_back(x0, y, z, 0.3f);
}

// Ground points over [x0, x1] × [y0, y1] at spacing 0.25 m with a little noise.
void add_ground(PointCloud& c, double x0, double x1, double y0, double y1) {
  std::mt19937 rng(1);
  std::normal_distribution<double> noise(0.0, 0.03);
  for (double x = x0; x <= x1; x += 0.25)
    for (double y = y0; y <= y1; y += 0.25) c.push_back(x, y, kGround + noise(rng), 0.1f);
}

// Points on the faces of `b` that face the sensor at the origin (what a LiDAR sees of it).
void add_visible_surface(PointCloud& c, const Box3D& b, double step = 0.1) {
  const PreparedBox p(b);
  const Eigen::Vector3d to_sensor = p.to_local(Eigen::Vector3d::Zero());
  for (int axis = 0; axis < 3; ++axis) {
    const double side = to_sensor[axis] > 0 ? 1.0 : -1.0;
    const int u = (axis + 1) % 3, v = (axis + 2) % 3;
    for (double a = -p.half[u]; a <= p.half[u]; a += step)
      for (double bb = -p.half[v]; bb <= p.half[v]; bb += step) {
        Eigen::Vector3d q;
        q[axis] = side * p.half[axis];
        q[u] = a;
        q[v] = bb;
        // Back to the sensor frame.
        const Eigen::Vector3d w(p.cos_yaw * q.x() - p.sin_yaw * q.y() + p.center.x(),
                                p.sin_yaw * q.x() + p.cos_yaw * q.y() + p.center.y(),
                                q.z() + p.center.z());
        c.push_back(static_cast<float>(w.x()), static_cast<float>(w.y()), static_cast<float>(w.z()),
                    0.5f);
      }
  }
}

std::vector<std::size_t> kept(const std::vector<Box3D>& boxes, const PointCloud& cloud,
                              const FovFilterOptions& o) {
  return fov_filter(boxes, cloud, o).kept;
}

// ---- eq. (7) -----------------------------------------------------------------------------------

TEST(ShrinkFactor, Equation7) {
  const ShrinkOptions o;
  EXPECT_DOUBLE_EQ(shrink_factor(0.0, o), 0.95);  // ε(0) = ε_max
  EXPECT_NEAR(shrink_factor(1.0, o), 0.8 + 0.15 * std::exp(-1.0), 1e-15);
  EXPECT_NEAR(shrink_factor(200.0, o), 0.8, 1e-15);  // ε → ε_min for large d
  double prev = 1.0;
  for (double d = 0; d < 20; d += 0.37) {  // strictly decreasing in d
    const double e = shrink_factor(d, o);
    EXPECT_LT(e, prev);
    EXPECT_GE(e, 0.8);
    prev = e;
  }
  ShrinkOptions slow{/*eps_max=*/0.9, /*eps_min=*/0.6, /*lambda_per_m=*/0.05};
  EXPECT_NEAR(shrink_factor(20.0, slow), 0.6 + 0.3 * std::exp(-1.0), 1e-15);
}

TEST(FovFilter, ShrunkenBoxAndOriginalKept) {
  const std::vector<Box3D> boxes{car(12.0, -3.5), car(2.0, 1.0, -1.2)};
  const auto r = fov_filter(boxes, PointCloud{}, opts());
  ASSERT_EQ(r.kept, (std::vector<std::size_t>{0, 1}));
  for (std::size_t i = 0; i < boxes.size(); ++i) {
    const auto& v = r.verdicts[i];
    EXPECT_NEAR(v.distance_m, boxes[i].center().norm(), 1e-12);
    EXPECT_NEAR(v.shrink, shrink_factor(v.distance_m), 1e-15);
    EXPECT_NEAR(v.shrunken.l, boxes[i].l * v.shrink, 1e-12);
    EXPECT_NEAR(v.shrunken.w, boxes[i].w * v.shrink, 1e-12);
    EXPECT_NEAR(v.shrunken.h, boxes[i].h * v.shrink, 1e-12);
    EXPECT_EQ(v.shrunken.x, boxes[i].x);
    EXPECT_EQ(v.shrunken.yaw, boxes[i].yaw);
  }
  EXPECT_GT(r.verdicts[1].shrink, r.verdicts[0].shrink);  // the nearer box shrinks less
}

// ---- line of sight on points --------------------------------------------------------------------

TEST(FovFilter, BoxBehindWallRejectedAndInTheOpenKept) {
  const std::vector<Box3D> boxes{car(20.0, 0.4)};
  PointCloud wall;
  add_wall(wall, 10.0, -5.0, 5.0, 2.0);
  add_ground(wall, 0.0, 30.0, -8.0, 8.0);
  const auto hidden = fov_filter(boxes, wall, opts());
  EXPECT_TRUE(hidden.kept.empty());
  EXPECT_EQ(hidden.verdicts[0].verdict, Verdict::not_visible);
  EXPECT_EQ(hidden.counts.not_visible, 1u);
  EXPECT_EQ(hidden.verdicts[0].rays_cast, 9);
  EXPECT_EQ(hidden.verdicts[0].rays_blocked_point, 9);
  EXPECT_GT(hidden.points_ground, 0u);

  PointCloud open;
  add_ground(open, 0.0, 30.0, -8.0, 8.0);
  const auto seen = fov_filter(boxes, open, opts());
  EXPECT_EQ(seen.kept, (std::vector<std::size_t>{0}));
  EXPECT_EQ(seen.verdicts[0].verdict, Verdict::kept);

  // A wall with a gap: the box is visible through the gap (one ray suffices).
  PointCloud gap;
  add_wall(gap, 10.0, -5.0, -0.3, 2.0);
  add_wall(gap, 10.0, 0.6, 5.0, 2.0);
  const auto through = fov_filter(boxes, gap, opts());
  EXPECT_EQ(through.kept, (std::vector<std::size_t>{0}));
  // A wall beyond the box does not hide it.
  PointCloud behind;
  add_wall(behind, 30.0, -5.0, 5.0, 2.0);
  EXPECT_EQ(kept(boxes, behind, opts()), (std::vector<std::size_t>{0}));
}

TEST(FovFilter, OwnSurfacePointsDoNotBlockButHideWhatIsBehind) {
  const Box3D near_car = car(15.0, 0.5, 0.2);
  PointCloud cloud;
  add_visible_surface(cloud, near_car, /*step=*/0.05);
  add_ground(cloud, 0.0, 40.0, -6.0, 6.0);
  // The car's own points lie between the sensor and the shrunken box's faces: they must not hide
  // it.
  EXPECT_EQ(kept({near_car}, cloud, opts()), (std::vector<std::size_t>{0}));
  // Without the car itself among the labels, a low box straight behind it is hidden by those
  // same points.
  const Box3D low_behind{30.0, 0.2, kGround + 0.5, 3.0, 1.6, 1.0, 0.2};
  const auto r = fov_filter(std::vector<Box3D>{low_behind}, cloud, opts());
  EXPECT_TRUE(r.kept.empty());
  EXPECT_EQ(r.verdicts[0].rays_blocked_point, 9);
  // A small margin suffices for points lying on the unshrunken box.
  auto o = opts();
  o.own_box_margin_m = 0.01;
  EXPECT_EQ(kept({near_car}, cloud, o), (std::vector<std::size_t>{0}));
}

TEST(FovFilter, GroundRuleDecidesWhetherLowPointsOccupy) {
  // A low object (0.1 m tall, debris) behind a band of points just above the ground (< 0.3 m).
  // (Anything taller shows its top over the band, as it would in a real scan.)
  const Box3D low{12.0, 0.0, kGround + 0.05, 1.0, 1.0, 0.1, 0.0};
  PointCloud band;
  for (double y = -3; y <= 3; y += 0.05)
    for (double z = kGround; z <= kGround + 0.28; z += 0.04)
      for (double x = 10.6; x <= 11.2; x += 0.05) band.push_back(x, y, z, 0.1f);
  auto o = opts();
  const auto with_rule = fov_filter(std::vector<Box3D>{low}, band, o);
  EXPECT_EQ(with_rule.kept, (std::vector<std::size_t>{0}));
  EXPECT_EQ(with_rule.points_used, 0u);
  EXPECT_EQ(with_rule.points_ground, band.size());
  o.exclude_ground = false;
  EXPECT_TRUE(kept({low}, band, o).empty());
  // The clearance follows the mount height: a sensor mounted higher sees the band as obstacles.
  o.exclude_ground = true;
  o.mount_height_m = kMount + 0.5;
  EXPECT_TRUE(kept({low}, band, o).empty());
}

// A wall at x = x0 as a 32-beam LiDAR samples it: one row of points per beam (elevations every
// gap_deg from +10° down), dense along y.
PointCloud ring_wall(double x0, double gap_deg) {
  PointCloud c;
  for (double el = 10.0; el >= -30.0; el -= gap_deg) {
    const double z = x0 * std::tan(el * std::numbers::pi / 180.0);
    if (z < kGround || z > 3.0) continue;
    for (double y = -6; y <= 6; y += 0.05) c.push_back(x0, y, z, 0.2f);
  }
  return c;
}

TEST(FovFilter, BeamGapFillClosesTheGapsBetweenRings) {
  // At 20 m, rings 1.3° apart are 0.45 m apart: more than a 0.2 m voxel, so rays slip between
  // them unless each return fills its column over ±r·gap/2.
  const PointCloud wall = ring_wall(20.0, 1.3);
  const std::vector<Box3D> boxes{car(30.0, 0.5)};
  auto o = opts();
  const auto open = fov_filter(boxes, wall, o);
  EXPECT_EQ(open.kept, (std::vector<std::size_t>{0}));  // seen through a gap
  EXPECT_GT(open.verdicts[0].rays_blocked_point, 0);    // though some rays hit a ring
  o.beam_gap_deg = 1.3;
  const auto closed = fov_filter(boxes, wall, o);
  EXPECT_TRUE(closed.kept.empty());
  EXPECT_EQ(closed.verdicts[0].rays_blocked_point, 9);
  EXPECT_GT(closed.occupied_voxels, open.occupied_voxels);
  EXPECT_EQ(closed.points_used, open.points_used);  // points, not filled voxels
  // The fill keeps the own-points rule: a car sampled ring by ring is not hidden by itself.
  const Box3D near_car = car(18.0, 0.5, 0.2);
  PointCloud surface;
  add_visible_surface(surface, near_car, /*step=*/0.05);
  PointCloud rings;  // keep only the points near a ring elevation (as a LiDAR would see them)
  for (std::size_t i = 0; i < surface.size(); ++i) {
    const auto p = surface.point(i);
    const double el = std::atan2(p.z(), std::hypot(p.x(), p.y())) * 180.0 / std::numbers::pi;
    const double ring = std::round((10.0 - el) / 1.3);
    if (std::abs((10.0 - el) - ring * 1.3) < 0.1) rings.push_back(p.x(), p.y(), p.z(), 0.5f);
  }
  ASSERT_GT(rings.size(), 20u);
  EXPECT_EQ(kept({near_car}, rings, o), (std::vector<std::size_t>{0}));
  // ... but it hides a low box behind it.
  const Box3D low_behind{30.0, 0.2, kGround + 0.5, 3.0, 1.6, 1.0, 0.2};
  EXPECT_TRUE(kept({low_behind}, rings, o).empty());
  o.beam_gap_deg = 25;
  EXPECT_THROW((void)fov_filter(boxes, wall, o), ConfigError);
}

TEST(FovFilter, MeanBeamGapOfALidar) {
  core::LidarSpec v2x;
  v2x.vertical_angles_deg = core::LidarSpec::uniform_angles(32, 10.0, -30.0);
  EXPECT_NEAR(mean_beam_gap_deg(v2x), 40.0 / 31.0, 1e-12);
  core::LidarSpec uneven;
  uneven.vertical_angles_deg = {-2.0, 3.0, -24.0, 0.5};  // any order
  EXPECT_NEAR(mean_beam_gap_deg(uneven), 27.0 / 3.0, 1e-12);
  core::LidarSpec one;
  one.vertical_angles_deg = {0.0};
  EXPECT_EQ(mean_beam_gap_deg(one), 0.0);
}

// ---- line of sight on boxes ---------------------------------------------------------------------

TEST(FovFilter, BoxHiddenBehindCloserAcceptedBoxRejected) {
  const Box3D truck{10.0, 0.2, kGround + 1.75, 8.0, 2.5, 3.5, 0.05};
  const Box3D hidden = car(22.0, 0.4, 0.1);
  const Box3D aside = car(22.0, -6.0, 0.1);
  // Given farthest first: the filter sorts by distance itself.
  const std::vector<Box3D> boxes{hidden, aside, truck};
  const auto r = fov_filter(boxes, PointCloud{}, opts());
  EXPECT_EQ(r.kept, (std::vector<std::size_t>{1, 2}));
  EXPECT_EQ(r.verdicts[0].verdict, Verdict::not_visible);
  EXPECT_EQ(r.verdicts[0].rays_blocked_box, 9);
  EXPECT_EQ(r.verdicts[0].rays_blocked_point, 0);
  // Rejected boxes do not block: a car just in front of the truck overlaps it, so the truck is
  // rejected (non-occlusion), and the car behind it is seen over the nearer car's roof.
  const Box3D front = car(5.5, 0.2, 0.05);
  const auto r2 = fov_filter(std::vector<Box3D>{hidden, truck, front}, PointCloud{}, opts());
  EXPECT_EQ(r2.verdicts[1].verdict, Verdict::overlapping);
  EXPECT_EQ(r2.kept, (std::vector<std::size_t>{0, 2}));
  // The learner's own body (a box around the sensor) hides nothing.
  const Box3D ego{0.0, 0.0, kGround + 0.8, 4.5, 1.9, 1.6 + 2 * kMount, 0.0};
  EXPECT_EQ(kept({ego, car(15.0, 0.0)}, PointCloud{}, opts()), (std::vector<std::size_t>{0, 1}));
}

TEST(FovFilter, CarBehindCarIsSeenOverItsRoof) {
  // A LiDAR mounted at 1.7 m looks over a 1.6 m car: the top corners of the car behind are visible,
  // as they are in real scans.
  const auto r = fov_filter(std::vector<Box3D>{car(10.0, 0.0, 0.0), car(20.0, 0.0, 0.0)},
                            PointCloud{}, opts());
  EXPECT_EQ(r.kept, (std::vector<std::size_t>{0, 1}));
  EXPECT_GT(r.verdicts[1].rays_blocked_box, 0);  // its centre and lower corners were blocked
  EXPECT_LT(r.verdicts[1].rays_blocked_box, r.verdicts[1].rays_cast);
}

// ---- non-occlusion ------------------------------------------------------------------------------

TEST(FovFilter, FartherOfTwoOverlappingBoxesRejected) {
  const Box3D a = car(15.0, 1.0, 0.05);
  const Box3D b = car(15.4, 0.0, 0.1);  // farther, footprint overlaps a's
  const auto r = fov_filter(std::vector<Box3D>{b, a}, PointCloud{}, opts());
  EXPECT_EQ(r.kept, (std::vector<std::size_t>{1}));
  EXPECT_EQ(r.verdicts[0].verdict, Verdict::overlapping);
  EXPECT_EQ(r.verdicts[0].overlaps_with, 1);
  EXPECT_EQ(r.counts.overlapping, 1u);
  // Boxes whose unshrunken footprints overlap a little, but whose shrunken ones do not, both stay.
  const Box3D c = car(15.0, 1.0 - 1.8, 0.0), d = car(15.0, 1.0, 0.0);
  EXPECT_EQ(kept({c, d}, PointCloud{}, opts()), (std::vector<std::size_t>{0, 1}));
}

// ---- range --------------------------------------------------------------------------------------

TEST(FovFilter, OutOfRangeRejected) {
  const std::vector<Box3D> boxes{car(69.0, 5.0), car(71.0, 0.0), car(-30.0, 65.0)};
  const auto r = fov_filter(boxes, PointCloud{}, opts());
  EXPECT_EQ(r.kept, (std::vector<std::size_t>{0}));
  EXPECT_EQ(r.verdicts[1].verdict, Verdict::out_of_range);
  EXPECT_EQ(r.verdicts[2].verdict, Verdict::out_of_range);
  EXPECT_EQ(r.counts.out_of_range, 2u);
  EXPECT_EQ(r.verdicts[1].rays_cast, 0);  // later rules were not evaluated
  // A sector LiDAR (120° centred on +x) does not see behind itself.
  core::LidarSpec rsu;
  rsu.range_m = 150.0;
  rsu.horizontal_fov_deg = 120.0;
  rsu.mount_height_m = 6.0;
  const auto o = options_for_lidar(rsu, opts());
  EXPECT_EQ(o.range_m, 150.0);
  EXPECT_EQ(o.mount_height_m, 6.0);
  EXPECT_EQ(kept({car(20.0, 30.0), car(20.0, 40.0), car(-20.0, 0.0)}, PointCloud{}, o),
            (std::vector<std::size_t>{0}));
}

// ---- switches -----------------------------------------------------------------------------------

TEST(FovFilter, EachSwitchTurnsItsRuleOff) {
  // Behind a wall.
  PointCloud wall;
  add_wall(wall, 10.0, -5.0, 5.0, 2.0);
  auto o = opts();
  o.line_of_sight = false;
  EXPECT_EQ(kept({car(20.0, 0.4)}, wall, o), (std::vector<std::size_t>{0}));
  o = opts();
  o.los_points = false;
  EXPECT_EQ(kept({car(20.0, 0.4)}, wall, o), (std::vector<std::size_t>{0}));
  o = opts();
  o.los_boxes = false;  // the wall still hides it
  EXPECT_TRUE(kept({car(20.0, 0.4)}, wall, o).empty());
  // Behind a closer box.
  const Box3D truck{10.0, 0.2, kGround + 1.75, 8.0, 2.5, 3.5, 0.05};
  o = opts();
  o.los_boxes = false;
  EXPECT_EQ(kept({truck, car(22.0, 0.4, 0.1)}, PointCloud{}, o), (std::vector<std::size_t>{0, 1}));
  o = opts();
  o.los_points = false;  // boxes still block
  EXPECT_EQ(kept({truck, car(22.0, 0.4, 0.1)}, PointCloud{}, o), (std::vector<std::size_t>{0}));
  // Overlap.
  o = opts();
  o.non_occlusion = false;
  EXPECT_EQ(kept({car(15.4, 0.0, 0.1), car(15.0, 1.0, 0.05)}, PointCloud{}, o),
            (std::vector<std::size_t>{0, 1}));
  // Range.
  o = opts();
  o.range = false;
  EXPECT_EQ(kept({car(71.0, 0.0)}, PointCloud{}, o), (std::vector<std::size_t>{0}));
  // Shrink: side by side 1.8 m apart, the unshrunken footprints (1.9 m wide) overlap.
  o = opts();
  o.shrink = false;
  const auto r =
      fov_filter(std::vector<Box3D>{car(15.0, -0.8, 0.0), car(15.0, 1.0, 0.0)}, PointCloud{}, o);
  EXPECT_EQ(r.kept.size(), 1u);
  EXPECT_EQ(r.verdicts[0].shrink, 1.0);
  EXPECT_EQ(r.verdicts[0].shrunken, (Box3D{car(15.0, -0.8, 0.0)}));
}

// ---- inputs -------------------------------------------------------------------------------------

TEST(FovFilter, EmptyInputs) {
  PointCloud wall;
  add_wall(wall, 10.0, -5.0, 5.0, 2.0);
  const auto none = fov_filter(std::vector<Box3D>{}, wall, opts());
  EXPECT_TRUE(none.kept.empty());
  EXPECT_TRUE(none.verdicts.empty());
  EXPECT_EQ(none.counts.input, 0u);
  const auto no_cloud = fov_filter(std::vector<Box3D>{car(20.0, 0.4)}, PointCloud{}, opts());
  EXPECT_EQ(no_cloud.kept, (std::vector<std::size_t>{0}));
  EXPECT_EQ(no_cloud.occupied_voxels, 0u);
}

TEST(FovFilter, NanPointsAreIgnoredAndCounted) {
  PointCloud wall;
  add_wall(wall, 10.0, -5.0, 5.0, 2.0);
  PointCloud with_nan = wall;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int i = 0; i < 50; ++i) with_nan.push_back(nan, 0.f, 0.f, 0.f);
  with_nan.push_back(15.f, std::numeric_limits<float>::infinity(), 0.f, 0.f);
  const std::vector<Box3D> boxes{car(20.0, 0.4), car(20.0, -12.0)};
  const auto a = fov_filter(boxes, wall, opts());
  const auto b = fov_filter(boxes, with_nan, opts());
  EXPECT_EQ(a.kept, b.kept);
  EXPECT_EQ(b.kept, (std::vector<std::size_t>{1}));
  EXPECT_EQ(b.points_non_finite, 51u);
  EXPECT_EQ(b.points_used, a.points_used);
  // A cloud of nothing but NaN hides nothing.
  PointCloud all_nan;
  for (int i = 0; i < 10; ++i) all_nan.push_back(nan, nan, nan, nan);
  EXPECT_EQ(kept(boxes, all_nan, opts()), (std::vector<std::size_t>{0, 1}));
}

TEST(FovFilter, BadBoxesAndOptionsThrow) {
  Box3D nan_box = car(10, 0);
  nan_box.yaw = std::nan("");
  try {
    (void)fov_filter(std::vector<Box3D>{car(5, 0), nan_box}, PointCloud{}, opts());
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    EXPECT_EQ(e.field(), "boxes[1]");
  }
  Box3D flat = car(10, 0);
  flat.h = 0;
  EXPECT_THROW((void)fov_filter(std::vector<Box3D>{flat}, PointCloud{}, opts()), DataError);

  const auto bad = [](auto mutate, const char* key) {
    auto o = opts();
    mutate(o);
    try {
      (void)fov_filter(std::vector<Box3D>{}, PointCloud{}, o);
      ADD_FAILURE() << "expected ConfigError for " << key;
    } catch (const ConfigError& e) {
      EXPECT_EQ(e.key(), key);
    }
  };
  bad([](FovFilterOptions& o) { o.eps.eps_max = 1.2; }, "eps.eps_max");
  bad([](FovFilterOptions& o) { o.eps.eps_min = 0.97; }, "eps.eps_min");  // > eps_max
  bad([](FovFilterOptions& o) { o.eps.lambda_per_m = -1; }, "eps.lambda_per_m");
  bad([](FovFilterOptions& o) { o.range_m = 0; }, "range_m");
  bad([](FovFilterOptions& o) { o.range_m = std::nan(""); }, "range_m");
  bad([](FovFilterOptions& o) { o.voxel_size_m = -0.2; }, "voxel_size_m");
  bad([](FovFilterOptions& o) { o.horizontal_fov_deg = 400; }, "horizontal_fov_deg");
  bad([](FovFilterOptions& o) { o.own_box_margin_m = -0.1; }, "own_box_margin_m");
  bad([](FovFilterOptions& o) { o.mount_height_m = 0; }, "mount_height_m");
  bad([](FovFilterOptions& o) { o.sensor_origin.x() = std::nan(""); }, "sensor_origin");
}

// Property: the kept set does not depend on the input order (ties in distance included).
TEST(FovFilter, ResultIndependentOfInputOrder) {
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> pos(-40.0, 40.0), yaw(-3.1, 3.1);
  std::vector<Box3D> boxes;
  for (int i = 0; i < 60; ++i) boxes.push_back(car(pos(rng), pos(rng), yaw(rng)));
  boxes.push_back(car(-boxes[0].x, -boxes[0].y));  // the same distance as box 0
  PointCloud cloud;
  add_wall(cloud, 10.0, -5.0, 5.0, 2.0);
  add_wall(cloud, -12.0, -20.0, -8.0, 3.0);
  const auto r = fov_filter(boxes, cloud, opts());
  EXPECT_GT(r.counts.kept, 5u);
  EXPECT_GT(r.counts.not_visible + r.counts.overlapping, 0u);
  EXPECT_EQ(r.counts.kept + r.counts.not_visible + r.counts.overlapping + r.counts.out_of_range,
            boxes.size());

  std::vector<std::size_t> perm(boxes.size());
  std::iota(perm.begin(), perm.end(), std::size_t{0});
  std::shuffle(perm.begin(), perm.end(), rng);
  std::vector<Box3D> shuffled;
  for (const std::size_t p : perm) shuffled.push_back(boxes[p]);
  const auto s = fov_filter(shuffled, cloud, opts());
  std::vector<std::size_t> back;
  for (const std::size_t k : s.kept) back.push_back(perm[k]);
  std::sort(back.begin(), back.end());
  EXPECT_EQ(back, r.kept);
}

// Property: a workspace reused across frames (different clouds, options and boxes) gives the
// same results as a fresh one.
TEST(FovFilter, WorkspaceReuseGivesTheSameResults) {
  PointCloud wall, gap_wall = ring_wall(20.0, 1.3), empty;
  add_wall(wall, 10.0, -5.0, 5.0, 2.0);
  auto with_gap = opts();
  with_gap.beam_gap_deg = 1.3;
  auto no_points = opts();
  no_points.los_points = false;
  const std::vector<Box3D> a{car(20.0, 0.4), car(20.0, -12.0), car(30.0, 0.5)};
  const std::vector<Box3D> b{car(30.0, 0.5), car(15.0, 1.0, 0.05), car(15.4, 0.0, 0.1)};
  struct Case {
    const std::vector<Box3D>* boxes;
    const PointCloud* cloud;
    FovFilterOptions o;
  };
  const std::vector<Case> cases{{&a, &wall, opts()},     {&b, &gap_wall, with_gap},
                                {&a, &gap_wall, opts()}, {&b, &empty, opts()},
                                {&a, &wall, no_points},  {&a, &wall, opts()}};
  FovFilterWorkspace ws;
  for (std::size_t c = 0; c < cases.size(); ++c) {
    const auto fresh = fov_filter(*cases[c].boxes, *cases[c].cloud, cases[c].o);
    const auto reused = fov_filter(*cases[c].boxes, *cases[c].cloud, cases[c].o, ws);
    EXPECT_EQ(fresh.kept, reused.kept) << "case " << c;
    EXPECT_EQ(fresh.occupied_voxels, reused.occupied_voxels) << "case " << c;
    for (std::size_t i = 0; i < fresh.verdicts.size(); ++i) {
      EXPECT_EQ(fresh.verdicts[i].verdict, reused.verdicts[i].verdict);
      EXPECT_EQ(fresh.verdicts[i].rays_blocked_point, reused.verdicts[i].rays_blocked_point);
    }
  }
}

TEST(PreparedBox, LineIntervalMatchesSampling) {
  const Box3D b{3.0, -1.0, 0.5, 4.0, 2.0, 1.5, 0.7};
  const PreparedBox p(b);
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-6.0, 6.0);
  int hits = 0;
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector3d o(u(rng), u(rng), u(rng)), e(u(rng) + 3, u(rng), u(rng));
    const Eigen::Vector3d d = e - o;
    double t0 = 0, t1 = 0;
    const bool hit = p.line_interval(o, d, &t0, &t1);
    for (int k = -2000; k <= 4000; ++k) {
      const double t = k / 2000.0;
      const bool inside = b.contains(o + t * d);
      if (inside) {
        ASSERT_TRUE(hit);
        EXPECT_GE(t, t0 - 1e-9);
        EXPECT_LE(t, t1 + 1e-9);
      } else if (hit && t > t0 + 1e-3 && t < t1 - 1e-3) {
        ADD_FAILURE() << "t = " << t << " is inside [" << t0 << ", " << t1
                      << "] but not in the box";
      }
    }
    hits += hit;
  }
  EXPECT_GT(hits, 20);
}

}  // namespace
}  // namespace lde::labels
