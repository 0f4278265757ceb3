// Simulator benchmarks: LiDAR rays/s per core (simple scene, the town, a full frame scene) and
// frames/s per preset (one core and all cores).
#include <benchmark/benchmark.h>

#include <memory>

#include "lde/sim/lidar.hpp"
#include "lde/sim/sim_dataset.hpp"

namespace {

using namespace lde;

core::LidarSpec source_lidar() { return sim::preset("source").vehicle_lidar; }

// Rays of one 64 × 1024 scan in a closed box (every ray hits): the Embree floor.
void BM_RaysSimpleScene(benchmark::State& state) {
  const sim::RayScene scene({sim::make_box(-40, 40, -40, 40, -2, 10, {0.4f, 0.0f})});
  sim::ScanOptions o;
  o.threads = static_cast<int>(state.range(0));
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation().z() = 1.9;
  std::uint64_t rays = 0;
  for (auto _ : state) {
    auto r = sim::scan(scene, source_lidar(), T, 1, o);
    rays += r.rays;
    benchmark::DoNotOptimize(r.cloud.data());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(rays));
  state.counters["threads"] = static_cast<double>(o.threads);
}
BENCHMARK(BM_RaysSimpleScene)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

struct TownFixture {
  std::shared_ptr<const sim::SequenceWorld> world;
  std::unique_ptr<sim::RayScene> town;
  std::unique_ptr<sim::RayScene> frame;
  TownFixture() {
    sim::SimDataset ds(sim::default_options("source", 0));
    world = ds.sequence(0);
    town = std::make_unique<sim::RayScene>(std::vector<sim::TriangleMesh>{world->static_mesh});
    const sim::FrameWorld fw = ds.frame_world(0);
    std::vector<sim::TriangleMesh> dyn(fw.actors.size());
    for (std::size_t k = 0; k < fw.actors.size(); ++k) {
      const auto& a = world->actors[fw.actors[k]];
      dyn[k].append(*a.mesh, Eigen::Affine3f(a.pose(0).cast<float>().matrix()));
    }
    frame = std::make_unique<sim::RayScene>(dyn, town.get());
  }
};
const TownFixture& town_fixture() {
  static const TownFixture f;
  return f;
}

// One learner scan in the town: static only, and the frame scene (town instanced + actors).
void BM_RaysTown(benchmark::State& state) {
  const TownFixture& f = town_fixture();
  const sim::RayScene& scene = state.range(0) == 0 ? *f.town : *f.frame;
  sim::ScanOptions o;
  o.threads = 1;
  const Eigen::Isometry3d T = f.world->sensor_pose(0, 0.0);
  std::uint64_t rays = 0;
  for (auto _ : state) {
    auto r = sim::scan(scene, source_lidar(), T, 1, o);
    rays += r.rays;
    benchmark::DoNotOptimize(r.cloud.data());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(rays));
  state.SetLabel(state.range(0) == 0 ? "town only, 1 thread" : "town + actors, 1 thread");
}
BENCHMARK(BM_RaysTown)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// Frames of each preset made on the fly (sequence world cached, as when reading a dataset in
// order); items = frames, so items/s = frames/s.
void BM_Frames(benchmark::State& state, const char* preset) {
  sim::SimOptions o = sim::default_options(preset, 0);
  o.sequences = 1;
  o.frames_per_sequence = 25;
  o.threads = static_cast<int>(state.range(0));
  const sim::SimDataset ds(o);
  (void)ds.frame(0);  // builds and caches the sequence world
  std::size_t i = 0, rays_per_frame = 0;
  for (auto _ : state) {
    auto f = ds.frame(i++ % ds.size());
    benchmark::DoNotOptimize(f.agents.data());
    rays_per_frame = 0;
    for (const auto& a : f.agents)
      rays_per_frame += static_cast<std::size_t>(a.lidar.beams()) * a.lidar.azimuth_steps;
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
  state.counters["rays_per_frame"] = static_cast<double>(rays_per_frame);
}
BENCHMARK_CAPTURE(BM_Frames, source, "source")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Frames, v2xsim, "v2xsim")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Frames, dair, "dair")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Building a sequence world (town, traffic, agents) and its static Embree scene.
void BM_SequenceWorld(benchmark::State& state) {
  int s = 0;
  for (auto _ : state) {
    const sim::SequenceWorld w = sim::generate_sequence(sim::preset("source"), 0, s++, 2.5);
    const sim::RayScene town(std::vector<sim::TriangleMesh>{w.static_mesh});
    benchmark::DoNotOptimize(town.geometry_count());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_SequenceWorld)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
