// PCD decoding rates (points/s) for a scan of OPV2V's size (~120k points), per encoding, and the
// readers' per-object point counting (objects × points tests/s).
#include <benchmark/benchmark.h>

#include <random>

#include "lde/io/object_points.hpp"
#include "lde/io/pcd.hpp"

namespace {

lde::core::PointCloud scan(std::size_t n) {
  std::mt19937 rng(3);
  std::normal_distribution<float> g(0.0f, 25.0f);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  lde::core::PointCloud c;
  c.xyzi.reserve(4 * n);
  for (std::size_t i = 0; i < n; ++i) {
    const float p[4] = {g(rng), g(rng), 0.05f * g(rng), u(rng)};
    c.xyzi.insert(c.xyzi.end(), p, p + 4);
  }
  return c;
}

void BM_ParsePcd(benchmark::State& state) {
  const auto enc = static_cast<lde::io::PcdEncoding>(state.range(0));
  const auto cloud = scan(120000);
  const std::string bytes = lde::io::encode_pcd(cloud, {.encoding = enc, .rgb_intensity = true});
  for (auto _ : state) {
    auto c = lde::io::parse_pcd(bytes, "bench.pcd");
    benchmark::DoNotOptimize(c.xyzi.data());
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(cloud.size()));
  state.SetLabel(enc == lde::io::PcdEncoding::ascii ? "ascii" : enc == lde::io::PcdEncoding::binary ? "binary"
                                                                                                  : "binary_compressed");
}
BENCHMARK(BM_ParsePcd)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

void BM_EncodePcd(benchmark::State& state) {
  const auto enc = static_cast<lde::io::PcdEncoding>(state.range(0));
  const auto cloud = scan(120000);
  for (auto _ : state) {
    auto s = lde::io::encode_pcd(cloud, {.encoding = enc, .rgb_intensity = true});
    benchmark::DoNotOptimize(s.data());
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(cloud.size()));
}
BENCHMARK(BM_EncodePcd)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

// 100 boxes against a 120k-point scan: what every reader does per agent and frame.
void BM_CountObjectPoints(benchmark::State& state) {
  lde::core::Frame f;
  f.agents.resize(1);
  f.agents[0].cloud = scan(120000);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> pos(-50, 50), yaw(-3.14, 3.14);
  for (int i = 0; i < 100; ++i) {
    lde::core::Object o;
    o.id = i;
    o.box_world = {pos(rng), pos(rng), 0.0, 4.5, 1.9, 1.6, yaw(rng)};
    f.objects.push_back(o);
  }
  for (auto _ : state) {
    lde::io::count_object_points(f);
    benchmark::DoNotOptimize(f.objects[0].points_per_agent.data());
  }
  state.SetItemsProcessed(state.iterations() * 100 * 120000);
}
BENCHMARK(BM_CountObjectPoints)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
