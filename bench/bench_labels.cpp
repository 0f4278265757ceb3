// FoV filter benchmark (issue 8): ms per frame for 100 CP boxes and 100 k LiDAR points, one core.
//
// The frame is synthetic but shaped like a real one: a 64-beam LiDAR (+2°…−24.9°, mount 1.9 m,
// 120 m) ray-cast against the ground, 100 cars (5–65 m away) and 30 buildings, giving exactly
// 100 000 points; the boxes are the cars with position/size noise (CP-like errors), so some are
// hidden by buildings or by other cars and the traversals have realistic lengths.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"
#include "lde/labels/fov_filter.hpp"
#include "lde/labels/geometry.hpp"
#include "lde/labels/voxel_occupancy.hpp"

namespace {

using lde::core::Box3D;
using lde::core::PointCloud;
using lde::labels::PreparedBox;

constexpr double kMount = 1.9;
constexpr std::size_t kPoints = 100'000;
constexpr std::size_t kBoxes = 100;

struct Scene {
  std::vector<Box3D> labels;  // the filter's input
  PointCloud cloud;
};

Scene make_scene() {
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const double ground = -kMount;
  std::vector<Box3D> cars;
  while (cars.size() < kBoxes) {
    const double r = 5.0 + 60.0 * u01(rng), a = 2 * std::numbers::pi * u01(rng);
    const Box3D c{r * std::cos(a),
                  r * std::sin(a),
                  ground + 0.8,
                  4.5,
                  1.9,
                  1.6,
                  std::numbers::pi * (2 * u01(rng) - 1)};
    bool free = true;
    for (const Box3D& o : cars) free = free && std::hypot(o.x - c.x, o.y - c.y) > 5.5;
    if (free) cars.push_back(c);
  }
  std::vector<Box3D> buildings;
  while (buildings.size() < 30) {
    const double r = 20.0 + 80.0 * u01(rng), a = 2 * std::numbers::pi * u01(rng);
    const Box3D b{r * std::cos(a),
                  r * std::sin(a),
                  ground + 5.0,
                  8 + 10 * u01(rng),
                  8 + 10 * u01(rng),
                  10.0,
                  std::numbers::pi * u01(rng)};
    bool free = true;
    for (const Box3D& c : cars) free = free && std::hypot(b.x - c.x, b.y - c.y) > 14.0;
    if (free) buildings.push_back(b);
  }
  std::vector<PreparedBox> solids;
  for (const Box3D& b : cars) solids.emplace_back(b);
  for (const Box3D& b : buildings) solids.emplace_back(b);

  Scene s;
  const int beams = 64;
  std::normal_distribution<double> noise(0.0, 0.02);
  for (int steps = 1600; s.cloud.size() < kPoints; steps += 200) {
    s.cloud = PointCloud{};
    const Eigen::Vector3d o = Eigen::Vector3d::Zero();
    for (int b = 0; b < beams; ++b) {
      const double el = (2.0 - (2.0 + 24.9) * b / (beams - 1)) * std::numbers::pi / 180.0;
      for (int k = 0; k < steps; ++k) {
        const double az = 2 * std::numbers::pi * k / steps;
        const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                                std::sin(el));
        double best = 120.0;
        if (d.z() < 0) best = std::min(best, ground / d.z());
        for (const PreparedBox& p : solids) {
          double t0, t1;
          if (p.line_interval(o, d, &t0, &t1) && t0 > 0 && t0 < best) best = t0;
        }
        if (best >= 120.0) continue;
        const Eigen::Vector3d q = d * (best + noise(rng));
        s.cloud.push_back(static_cast<float>(q.x()), static_cast<float>(q.y()),
                          static_cast<float>(q.z()), 0.5f);
      }
    }
  }
  s.cloud.xyzi.resize(4 * kPoints);

  std::normal_distribution<double> pos(0.0, 0.3), size(1.0, 0.05), yaw(0.0, 0.05);
  for (const Box3D& c : cars) {
    Box3D l = c;
    l.x += pos(rng);
    l.y += pos(rng);
    l.l *= size(rng);
    l.w *= size(rng);
    l.yaw = lde::core::normalize_angle(l.yaw + yaw(rng));
    s.labels.push_back(l);
  }
  return s;
}

const Scene& scene() {
  static const Scene s = make_scene();
  return s;
}

lde::labels::FovFilterOptions options() {
  lde::labels::FovFilterOptions o;
  o.mount_height_m = kMount;
  o.range_m = 120.0;
  return o;
}

void set_counters(benchmark::State& state, const lde::labels::FovFilterResult& r) {
  state.counters["kept"] = static_cast<double>(r.counts.kept);
  state.counters["not_visible"] = static_cast<double>(r.counts.not_visible);
  state.counters["overlapping"] = static_cast<double>(r.counts.overlapping);
  state.counters["points"] = static_cast<double>(kPoints);
  state.counters["voxels"] = static_cast<double>(r.occupied_voxels);
  double rays = 0;
  for (const auto& v : r.verdicts) rays += v.rays_cast;
  state.counters["rays"] = rays;
}

// The whole stage per frame: occupancy build + all rules.
void BM_FovFilter(benchmark::State& state) {
  const Scene& s = scene();
  const auto o = options();
  lde::labels::FovFilterResult r;
  for (auto _ : state) {
    r = lde::labels::fov_filter(s.labels, s.cloud, o);
    benchmark::DoNotOptimize(r.kept.data());
  }
  set_counters(state, r);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(s.labels.size()));
  state.SetLabel("items = boxes");
}
BENCHMARK(BM_FovFilter)->Unit(benchmark::kMillisecond);

// The same with a workspace reused across frames (what `lde filter` does).
void BM_FovFilterWorkspace(benchmark::State& state) {
  const Scene& s = scene();
  const auto o = options();
  lde::labels::FovFilterWorkspace workspace;
  lde::labels::FovFilterResult r;
  for (auto _ : state) {
    r = lde::labels::fov_filter(s.labels, s.cloud, o, workspace);
    benchmark::DoNotOptimize(r.kept.data());
  }
  set_counters(state, r);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(s.labels.size()));
}
BENCHMARK(BM_FovFilterWorkspace)->Unit(benchmark::kMillisecond);

// With the beam-gap fill of the source LiDAR (64 beams over 26.9°: 0.427° apart).
void BM_FovFilterBeamGap(benchmark::State& state) {
  const Scene& s = scene();
  auto o = options();
  o.beam_gap_deg = (2.0 + 24.9) / 63.0;
  lde::labels::FovFilterResult r;
  for (auto _ : state) {
    r = lde::labels::fov_filter(s.labels, s.cloud, o);
    benchmark::DoNotOptimize(r.kept.data());
  }
  set_counters(state, r);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(s.labels.size()));
}
BENCHMARK(BM_FovFilterBeamGap)->Unit(benchmark::kMillisecond);

// The rules without the point occupancy (boxes, overlap, range only).
void BM_FovFilterNoPoints(benchmark::State& state) {
  const Scene& s = scene();
  auto o = options();
  o.los_points = false;
  lde::labels::FovFilterResult r;
  for (auto _ : state) {
    r = lde::labels::fov_filter(s.labels, s.cloud, o);
    benchmark::DoNotOptimize(r.kept.data());
  }
  set_counters(state, r);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(s.labels.size()));
}
BENCHMARK(BM_FovFilterNoPoints)->Unit(benchmark::kMillisecond);

// Building the occupancy alone (once per frame).
void BM_OccupancyBuild(benchmark::State& state) {
  const Scene& s = scene();
  lde::labels::OccupancyOptions o;
  o.min_z_m = -kMount + 0.3;
  lde::labels::VoxelOccupancy occ(o);
  for (auto _ : state) {
    occ.build(s.cloud.span());
    benchmark::ClobberMemory();
  }
  state.counters["voxels"] = static_cast<double>(occ.stats().occupied_voxels);
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(kPoints));
  state.SetLabel("items = points");
}
BENCHMARK(BM_OccupancyBuild)->Unit(benchmark::kMillisecond);

// Raw traversal rate: rays of 5–65 m through an empty grid.
void BM_TraverseVoxels(benchmark::State& state) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-46.0, 46.0);
  std::vector<Eigen::Vector3d> ends(1024);
  for (auto& e : ends) e = Eigen::Vector3d(u(rng), u(rng), -1.0);
  std::int64_t voxels = 0;
  for (auto _ : state) {
    for (const auto& e : ends) {
      lde::labels::traverse_voxels(Eigen::Vector3d::Zero(), e, 0.2,
                                   [&](const lde::labels::VoxelKey&, double, double) {
                                     ++voxels;
                                     return true;
                                   });
    }
    benchmark::DoNotOptimize(voxels);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(ends.size()));
  state.counters["voxels/s"] =
      benchmark::Counter(static_cast<double>(voxels), benchmark::Counter::kIsRate);
  state.SetLabel("items = rays");
}
BENCHMARK(BM_TraverseVoxels);

}  // namespace

BENCHMARK_MAIN();
