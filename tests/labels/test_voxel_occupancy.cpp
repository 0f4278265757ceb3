#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <tuple>
#include <vector>

#include "lde/core/error.hpp"
#include "lde/labels/voxel_occupancy.hpp"

namespace lde::labels {
namespace {

using Key = std::tuple<int, int, int>;
Key tup(const VoxelKey& k) { return {k.x, k.y, k.z}; }

// Exact reference: the closed interval of segment parameters t ∈ [0, 1] where a→b is inside the
// voxel's AABB (slab test). Returns false when they do not meet.
bool segment_voxel(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Key& k, double s,
                   double* t0, double* t1) {
  const Eigen::Vector3d d = b - a;
  const double lo[3] = {std::get<0>(k) * s, std::get<1>(k) * s, std::get<2>(k) * s};
  double u0 = 0.0, u1 = 1.0;
  for (int i = 0; i < 3; ++i) {
    if (d[i] == 0.0) {
      if (a[i] < lo[i] || a[i] > lo[i] + s) return false;
      continue;
    }
    double ta = (lo[i] - a[i]) / d[i], tb = (lo[i] + s - a[i]) / d[i];
    if (ta > tb) std::swap(ta, tb);
    u0 = std::max(u0, ta);
    u1 = std::min(u1, tb);
  }
  *t0 = u0;
  *t1 = u1;
  return u0 <= u1 + 1e-12;
}

struct Visit {
  Key key;
  double t_in, t_out;
};

std::vector<Visit> dda(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double s) {
  std::vector<Visit> out;
  traverse_voxels(a, b, s, [&](const VoxelKey& k, double t0, double t1) {
    out.push_back({tup(k), t0, t1});
    return true;
  });
  return out;
}

// Random segments, including ones that start on voxel boundaries and run along grid planes.
std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> random_segments(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  std::uniform_int_distribution<int> kind(0, 5);
  std::uniform_int_distribution<int> cell(-15, 15);
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> out;
  for (int i = 0; i < n; ++i) {
    Eigen::Vector3d a(u(rng), u(rng), u(rng)), b(u(rng), u(rng), u(rng));
    switch (kind(rng)) {
      case 0:
        a = Eigen::Vector3d(cell(rng), cell(rng), cell(rng)) * 0.2;
        break;  // on a corner
      case 1:
        b.y() = a.y();
        break;  // in a plane
      case 2:
        b.y() = a.y();
        b.z() = a.z();
        break;  // along an axis
      case 3:
        b = a + 1e-3 * (b - a);
        break;  // very short
      default:
        break;
    }
    out.emplace_back(a, b);
  }
  return out;
}

TEST(TraverseVoxels, MatchesExactBruteForceOnRandomSegments) {
  constexpr double s = 0.2;
  for (const auto& [a, b] : random_segments(600, 7)) {
    const auto visits = dda(a, b, s);
    ASSERT_FALSE(visits.empty());
    std::set<Key> visited;
    for (const auto& v : visits) visited.insert(v.key);
    EXPECT_EQ(visited.size(), visits.size()) << "a voxel visited twice";
    // Parameters run from 0 to 1 without gaps.
    EXPECT_DOUBLE_EQ(visits.front().t_in, 0.0);
    EXPECT_DOUBLE_EQ(visits.back().t_out, 1.0);
    for (std::size_t i = 0; i + 1 < visits.size(); ++i) {
      EXPECT_DOUBLE_EQ(visits[i].t_out, visits[i + 1].t_in);
      EXPECT_LE(visits[i].t_in, visits[i].t_out + 1e-12);
    }
    // Every visited voxel really meets the segment, over the interval reported.
    for (const auto& v : visits) {
      double t0, t1;
      ASSERT_TRUE(segment_voxel(a, b, v.key, s, &t0, &t1));
      if (t1 - t0 > 1e-9) {
        EXPECT_NEAR(v.t_in, t0, 1e-9);
        EXPECT_NEAR(v.t_out, t1, 1e-9);
      }
    }
    // Every voxel the segment crosses with positive length is visited (brute force over the
    // segment's bounding box of voxels).
    const VoxelKey lo{static_cast<int>(std::floor(std::min(a.x(), b.x()) / s)) - 1,
                      static_cast<int>(std::floor(std::min(a.y(), b.y()) / s)) - 1,
                      static_cast<int>(std::floor(std::min(a.z(), b.z()) / s)) - 1};
    const VoxelKey hi{static_cast<int>(std::floor(std::max(a.x(), b.x()) / s)) + 1,
                      static_cast<int>(std::floor(std::max(a.y(), b.y()) / s)) + 1,
                      static_cast<int>(std::floor(std::max(a.z(), b.z()) / s)) + 1};
    for (int x = lo.x; x <= hi.x; ++x)
      for (int y = lo.y; y <= hi.y; ++y)
        for (int z = lo.z; z <= hi.z; ++z) {
          double t0, t1;
          if (segment_voxel(a, b, {x, y, z}, s, &t0, &t1) && (t1 - t0) * (b - a).norm() > 1e-9) {
            EXPECT_TRUE(visited.count({x, y, z})) << "missed voxel " << x << "," << y << "," << z;
          }
        }
  }
}

TEST(TraverseVoxels, ContainsEveryVoxelOfFineSampling) {
  constexpr double s = 0.2;
  for (const auto& [a, b] : random_segments(300, 11)) {
    std::set<Key> visited;
    for (const auto& v : dda(a, b, s)) visited.insert(v.key);
    constexpr int kSamples = 20000;
    for (int i = 0; i <= kSamples; ++i) {
      const Eigen::Vector3d p = a + (b - a) * (static_cast<double>(i) / kSamples);
      ASSERT_TRUE(visited.count(tup(voxel_of(p, s))))
          << "sample " << i << " of segment (" << a.transpose() << ") -> (" << b.transpose() << ")";
    }
  }
}

TEST(TraverseVoxels, DegenerateSegmentVisitsOneVoxel) {
  const Eigen::Vector3d p(0.31, -0.05, 1.0);
  const auto v = dda(p, p, 0.2);
  ASSERT_EQ(v.size(), 1u);
  EXPECT_EQ(v[0].key, (Key{1, -1, 5}));
}

TEST(TraverseVoxels, StopsWhenVisitReturnsFalse) {
  int n = 0;
  const bool done = traverse_voxels(Eigen::Vector3d(0.1, 0.1, 0.1), Eigen::Vector3d(5.1, 0.1, 0.1),
                                    0.2, [&](const VoxelKey&, double, double) { return ++n < 3; });
  EXPECT_FALSE(done);
  EXPECT_EQ(n, 3);
}

std::vector<float> cloud_of(const std::vector<Eigen::Vector3f>& pts) {
  std::vector<float> xyzi;
  for (const auto& p : pts) xyzi.insert(xyzi.end(), {p.x(), p.y(), p.z(), 0.5f});
  return xyzi;
}

TEST(VoxelOccupancy, MarksVoxelsOfPointsAndCountsIgnoredOnes) {
  OccupancyOptions o;
  o.min_z_m = -1.5;
  VoxelOccupancy occ(o);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  occ.build(cloud_of({{1.05f, -0.35f, 0.1f},
                      {1.07f, -0.31f, 0.15f},  // same voxel (5, -2, 0)
                      {-3.3f, 7.9f, -1.1f},    // negative coordinates: voxel (-17, 39, -6)
                      {nan, 0.f, 0.f},
                      {0.f, inf, 0.f},
                      {2.f, 2.f, -1.6f}}));  // ground
  const auto& st = occ.stats();
  EXPECT_EQ(st.points_in, 6u);
  EXPECT_EQ(st.points_used, 3u);
  EXPECT_EQ(st.points_non_finite, 2u);
  EXPECT_EQ(st.points_ground, 1u);
  EXPECT_EQ(st.occupied_voxels, 2u);
  EXPECT_TRUE(occ.occupied({5, -2, 0}));
  EXPECT_TRUE(occ.occupied({-17, 39, -6}));
  EXPECT_FALSE(occ.occupied({5, -2, 1}));
  EXPECT_FALSE(occ.occupied({10, 10, -8}));  // the ground point's voxel
  int n = 0;
  occ.for_each_point({5, -2, 0}, [&](const Eigen::Vector3f& p) {
    EXPECT_NEAR(p.x(), 1.06f, 0.02f);
    ++n;
    return true;
  });
  EXPECT_EQ(n, 2);
  // Rebuilding replaces the contents.
  occ.build(cloud_of({{0.01f, 0.01f, 0.01f}}));
  EXPECT_FALSE(occ.occupied({5, -2, 0}));
  EXPECT_TRUE(occ.occupied({0, 0, 0}));
  EXPECT_EQ(occ.stats().occupied_voxels, 1u);
}

TEST(VoxelOccupancy, EmptyCloudAndBadInput) {
  VoxelOccupancy occ;
  occ.build({});
  EXPECT_EQ(occ.stats().occupied_voxels, 0u);
  EXPECT_FALSE(occ.occupied({0, 0, 0}));
  EXPECT_FALSE(occ.first_blocking(Eigen::Vector3d::Zero(), Eigen::Vector3d(10, 0, 0), 1.0,
                                  [](const VoxelKey&) { return true; }));
  const std::vector<float> bad(7, 0.f);
  EXPECT_THROW(occ.build(bad), DataError);
  OccupancyOptions o;
  o.voxel_size_m = 0;
  EXPECT_THROW(VoxelOccupancy{o}, ConfigError);
  o.voxel_size_m = std::nan("");
  EXPECT_THROW(VoxelOccupancy{o}, ConfigError);
}

TEST(VoxelOccupancy, ManyBricksSurviveRehashing) {
  // Enough distinct bricks (1.6 m) to grow the hash table several times.
  std::vector<Eigen::Vector3f> pts;
  for (int i = -40; i < 40; ++i)
    for (int j = -40; j < 40; ++j) pts.emplace_back(i * 1.6f + 0.05f, j * 1.6f + 0.05f, 0.05f);
  VoxelOccupancy occ;
  occ.build(cloud_of(pts));
  EXPECT_EQ(occ.stats().bricks, pts.size());
  EXPECT_EQ(occ.stats().occupied_voxels, pts.size());
  for (int i = -40; i < 40; ++i)
    for (int j = -40; j < 40; ++j) {
      ASSERT_TRUE(occ.occupied({i * 8, j * 8, 0}));
      ASSERT_FALSE(occ.occupied({i * 8 + 1, j * 8, 0}));
    }
}

// Differential: the first occupied voxel along random rays through a random cloud, by the
// traversal vs brute force over all occupied voxels (exact slab intervals) and vs fine sampling.
TEST(VoxelOccupancy, FirstBlockingMatchesBruteForce) {
  constexpr double s = 0.2;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-4.f, 4.f);
  std::vector<Eigen::Vector3f> pts;
  for (int i = 0; i < 1500; ++i) pts.emplace_back(u(rng), u(rng), u(rng));
  VoxelOccupancy occ;
  occ.build(cloud_of(pts));
  std::set<Key> occupied;
  for (const auto& p : pts) occupied.insert(tup(voxel_of(p.cast<double>(), s)));

  int hits = 0;
  for (const auto& [a, b] : random_segments(400, 5)) {
    VoxelKey hit;
    double t_hit = -1;
    const bool found = occ.first_blocking(
        a, b, 1.0, [](const VoxelKey&) { return true; }, &hit, &t_hit);
    // Brute force: the smallest entry parameter over occupied voxels met with positive length.
    double best = std::numeric_limits<double>::infinity();
    double best_touch = std::numeric_limits<double>::infinity();
    for (const Key& k : occupied) {
      double t0, t1;
      if (!segment_voxel(a, b, k, s, &t0, &t1)) continue;
      best_touch = std::min(best_touch, t0);
      if ((t1 - t0) * (b - a).norm() > 1e-9) best = std::min(best, t0);
    }
    if (std::isfinite(best)) {
      ASSERT_TRUE(found);
      // The traversal may stop earlier only at a voxel the segment merely touches.
      EXPECT_LE(t_hit, best + 1e-9);
      EXPECT_GE(t_hit, best_touch - 1e-9);
      EXPECT_TRUE(occupied.count(tup(hit)));
      ++hits;
    } else if (found) {
      EXPECT_TRUE(std::isfinite(best_touch)) << "hit a voxel the segment does not meet";
    }
    // Fine sampling: the first sampled occupied voxel is never before the traversal's hit.
    constexpr int kSamples = 20000;
    for (int i = 0; i <= kSamples; ++i) {
      const double t = static_cast<double>(i) / kSamples;
      if (occupied.count(tup(voxel_of(a + (b - a) * t, s)))) {
        ASSERT_TRUE(found);
        EXPECT_LE(t_hit, t + 1e-9);
        break;
      }
    }
  }
  EXPECT_GT(hits, 50);  // the test exercised real hits
}

TEST(VoxelOccupancy, FirstBlockingHonoursLimitAndPredicate) {
  // Points in voxels x = 10 and x = 20 along the x axis (y, z inside voxel 0).
  VoxelOccupancy occ;
  occ.build(cloud_of({{2.05f, 0.1f, 0.1f}, {4.05f, 0.1f, 0.1f}}));
  const Eigen::Vector3d a(0.1, 0.1, 0.1), b(6.1, 0.1, 0.1);
  VoxelKey hit;
  double t = 0;
  ASSERT_TRUE(occ.first_blocking(
      a, b, 1.0, [](const VoxelKey&) { return true; }, &hit, &t));
  EXPECT_EQ(hit, (VoxelKey{10, 0, 0}));
  EXPECT_NEAR(t, (2.0 - 0.1) / 6.0, 1e-12);
  // The predicate can declare a voxel free: the next one blocks.
  ASSERT_TRUE(occ.first_blocking(
      a, b, 1.0, [](const VoxelKey& k) { return k.x != 10; }, &hit, &t));
  EXPECT_EQ(hit, (VoxelKey{20, 0, 0}));
  // Voxels entered at or after t_limit do not count.
  EXPECT_FALSE(
      occ.first_blocking(a, b, (2.0 - 0.1) / 6.0 - 1e-9, [](const VoxelKey&) { return true; }));
  EXPECT_TRUE(
      occ.first_blocking(a, b, (2.0 - 0.1) / 6.0 + 1e-9, [](const VoxelKey&) { return true; }));
}

}  // namespace
}  // namespace lde::labels
