// Ray casting against known geometry: ranges, range limit, dropout, porosity, hit counts, threads.
#include <gtest/gtest.h>

#include <cmath>

#include "lde/core/error.hpp"
#include "lde/sim/lidar.hpp"
#include "lde/sim/mesh.hpp"

namespace lde::sim {
namespace {

core::LidarSpec flat_lidar(int steps, double range, double noise, double dropout) {
  core::LidarSpec s;
  s.vertical_angles_deg = {0.0};
  s.azimuth_steps = steps;
  s.range_m = range;
  s.range_noise_m = noise;
  s.dropout = dropout;
  return s;
}

// A wall facing the sensor: x in [20, 22], y in [-5, 5], z in [0, 4]; the sensor at (0, 0, 1).
TriangleMesh wall(double x0 = 20.0) {
  return make_box(static_cast<float>(x0), static_cast<float>(x0 + 2), -5, 5, 0, 4, {0.5f, 0.0f});
}

Eigen::Isometry3d sensor_at(double x, double y, double z, double yaw = 0) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}

TEST(Lidar, RayAgainstKnownBoxGivesItsDistanceWithinNoise) {
  const RayScene scene({wall()});
  const double sigma = 0.02;
  const ScanResult r = scan(scene, flat_lidar(3600, 100, sigma, 0.0), sensor_at(0, 0, 1), 7);
  ASSERT_GT(r.cloud.size(), 0u);
  // Every return is on the wall's front face x = 20: range = 20 / cos(azimuth).
  double sum_err = 0;
  for (std::size_t i = 0; i < r.cloud.size(); ++i) {
    const Eigen::Vector3f p = r.cloud.point(i);
    const double az = std::atan2(p.y(), p.x());
    const double expected = 20.0 / std::cos(az);
    const double err = p.norm() - expected;
    EXPECT_LT(std::abs(err), 5 * sigma) << "point " << i;
    EXPECT_NEAR(p.z(), 0.0, 1e-4);  // a flat beam from the sensor's height
    sum_err += err;
  }
  EXPECT_LT(std::abs(sum_err / r.cloud.size()), 0.01);  // unbiased
  // The wall spans atan(5/20) either side of +x: 3600 steps over 360°.
  const double expected_n = 2 * std::atan(5.0 / 20.0) / (2 * M_PI) * 3600;
  EXPECT_NEAR(static_cast<double>(r.cloud.size()), expected_n, 2.0);
  ASSERT_EQ(r.hits.size(), 1u);
  EXPECT_EQ(r.hits[0], r.cloud.size());
  EXPECT_EQ(r.rays, 3600u);
}

TEST(Lidar, SensorFrameFollowsThePose) {
  // Sensor at (10, 3) looking along −x... the wall is behind it; yaw π turns it around.
  const RayScene scene({wall()});
  const ScanResult r = scan(scene, flat_lidar(720, 100, 0.0, 0.0), sensor_at(30, 0, 1, M_PI), 1);
  ASSERT_GT(r.cloud.size(), 0u);
  for (std::size_t i = 0; i < r.cloud.size(); ++i) {
    // The back face x = 22 is 8 m ahead along the sensor's +x.
    EXPECT_GT(r.cloud.point(i).x(), 7.99f);
  }
}

TEST(Lidar, NoReturnBeyondRange) {
  const RayScene scene({wall(30.0)});
  EXPECT_EQ(scan(scene, flat_lidar(1024, 25.0, 0.02, 0.0), sensor_at(0, 0, 1), 3).cloud.size(), 0u);
  // A wall right at the limit: noise would push half the returns past it; none may pass.
  const RayScene edge({wall(29.98)});
  const auto lidar = flat_lidar(4096, 30.0, 0.05, 0.0);
  const ScanResult r = scan(edge, lidar, sensor_at(0, 0, 1), 3);
  for (std::size_t i = 0; i < r.cloud.size(); ++i) EXPECT_LE(r.cloud.point(i).norm(), 30.0f);
}

TEST(Lidar, DropoutFractionWithinTolerance) {
  // Inside a closed box every ray returns; a fraction `dropout` is lost.
  const RayScene room({make_box(-10, 10, -10, 10, -3, 3, {0.4f, 0.0f})});
  core::LidarSpec s = flat_lidar(1024, 50, 0.01, 0.3);
  s.vertical_angles_deg = core::LidarSpec::uniform_angles(64, 10, -20);
  const ScanResult r = scan(room, s, sensor_at(0, 0, 0), 11);
  const double kept = static_cast<double>(r.cloud.size()) / r.rays;
  EXPECT_NEAR(kept, 0.7, 0.01);  // 65 536 rays: σ of the fraction ≈ 0.002
  s.dropout = 0.0;
  EXPECT_EQ(scan(room, s, sensor_at(0, 0, 0), 11).cloud.size(), r.rays);
}

TEST(Lidar, PorousSurfacesLetSomeRaysThrough) {
  // A porous slab (50 %) in front of a wide wall: within the slab's angular extent a ray reaches
  // the wall only if it passes both faces of the slab, with probability 0.25.
  TriangleMesh leaves = make_box(10, 10.5, -5, 5, 0, 4, {0.4f, 0.5f});
  const RayScene scene({leaves, make_box(20, 22, -15, 15, 0, 4, {0.5f, 0.0f})});
  const ScanResult r = scan(scene, flat_lidar(36000, 100, 0.0, 0.0), sensor_at(0, 0, 1), 5);
  ASSERT_EQ(r.hits.size(), 2u);
  EXPECT_EQ(r.hits[0] + r.hits[1], r.cloud.size());
  int slab = 0, wall_behind = 0;
  for (std::size_t i = 0; i < r.cloud.size(); ++i) {
    const Eigen::Vector3f p = r.cloud.point(i);
    if (std::abs(std::atan2(p.y(), p.x())) > 25.0 * M_PI / 180.0) continue;
    (p.x() < 11.0f ? slab : wall_behind)++;
  }
  ASSERT_GT(slab + wall_behind, 2500);
  EXPECT_NEAR(static_cast<double>(wall_behind) / (slab + wall_behind), 0.25, 0.03);
}

TEST(Lidar, ExcludedGeometryIsSeenThrough) {
  const RayScene scene({make_box(-2, 2, -1, 1, 0, 1.5f, {0.5f, 0.0f}), wall()});
  ScanOptions o;
  o.exclude_geometry = 0;
  core::LidarSpec s = flat_lidar(1024, 100, 0.0, 0.0);
  s.vertical_angles_deg = {-2.0, 0.0, 2.0};
  const ScanResult r = scan(scene, s, sensor_at(0, 0, 1), 5, o);
  EXPECT_EQ(r.hits[0], 0u);
  EXPECT_GT(r.hits[1], 0u);
  o.exclude_geometry = -1;
  EXPECT_EQ(scan(scene, s, sensor_at(0, 0, 1), 5, o).hits[1], 0u);  // own body blocks everything
}

TEST(Lidar, ThreadCountDoesNotChangeTheScan) {
  const RayScene room({make_box(-10, 12, -9, 10, -3, 3, {0.4f, 0.3f}), wall(5.0)});
  core::LidarSpec s = flat_lidar(512, 50, 0.03, 0.1);
  s.vertical_angles_deg = core::LidarSpec::uniform_angles(32, 10, -20);
  ScanOptions one, four;
  one.threads = 1;
  four.threads = 4;
  const ScanResult a = scan(room, s, sensor_at(0.3, 0.2, 0.1, 0.4), 99, one);
  const ScanResult b = scan(room, s, sensor_at(0.3, 0.2, 0.1, 0.4), 99, four);
  EXPECT_EQ(a.cloud, b.cloud);
  EXPECT_EQ(a.hits, b.hits);
  const ScanResult c = scan(room, s, sensor_at(0.3, 0.2, 0.1, 0.4), 100, four);
  EXPECT_NE(a.cloud, c.cloud);  // another seed, other noise
}

TEST(Lidar, SectorFieldOfView) {
  const RayScene room({make_box(-10, 10, -10, 10, -3, 3, {0.4f, 0.0f})});
  core::LidarSpec s = flat_lidar(300, 50, 0.0, 0.0);
  s.horizontal_fov_deg = 120.0;
  const ScanResult r = scan(room, s, sensor_at(0, 0, 0), 1);
  ASSERT_EQ(r.cloud.size(), 300u);
  for (std::size_t i = 0; i < r.cloud.size(); ++i) {
    const Eigen::Vector3f p = r.cloud.point(i);
    EXPECT_LE(std::abs(std::atan2(p.y(), p.x())), 60.0 * M_PI / 180.0 + 1e-5);
  }
}

TEST(Lidar, IntensityFallsWithIncidence) {
  // A ground plane: the steeper the beam, the closer to normal incidence, the brighter.
  TriangleMesh ground;
  ground.vertices = {{-100, -100, 0}, {100, -100, 0}, {100, 100, 0}, {-100, 100, 0}};
  ground.triangles = {{0, 1, 2}, {0, 2, 3}};
  ground.materials = {{0.5f, 0.0f}, {0.5f, 0.0f}};
  const RayScene scene({ground});
  core::LidarSpec s = flat_lidar(64, 200, 0.0, 0.0);
  s.vertical_angles_deg = {-5.0, -45.0};
  ScanOptions o;
  o.noise = false;
  const ScanResult r = scan(scene, s, sensor_at(0, 0, 2), 1, o);
  ASSERT_EQ(r.cloud.size(), 128u);
  EXPECT_LT(r.cloud.intensity(0), r.cloud.intensity(64));
  EXPECT_GT(r.cloud.intensity(64), 0.0f);
  EXPECT_LE(r.cloud.intensity(64), 0.5f);
}

TEST(Lidar, BadSpecThrows) {
  const RayScene scene({wall()});
  core::LidarSpec s = flat_lidar(0, 100, 0, 0);
  EXPECT_THROW((void)scan(scene, s, sensor_at(0, 0, 1), 1), Error);
  s = flat_lidar(10, 0.0, 0, 0);
  EXPECT_THROW((void)scan(scene, s, sensor_at(0, 0, 1), 1), Error);
}

}  // namespace
}  // namespace lde::sim
