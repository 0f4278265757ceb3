// Geometry kernels: BEV IoU matrices and rotated NMS (issue 2 benchmarks).
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "lde/core/iou.hpp"

namespace {

// `n` car-sized boxes with random yaw, centres uniform in a square of side `extent_m`: 102.4 m is
// a whole scene (most pairs far apart), 10 m a crowded cluster (most pairs overlap: the clipping
// cost).
std::vector<lde::core::Box3D> random_boxes(std::size_t n, double extent_m, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> pos(-extent_m / 2, extent_m / 2), yaw(-3.14159, 3.14159);
  std::uniform_real_distribution<double> len(3.5, 5.5), wid(1.6, 2.2);
  std::vector<lde::core::Box3D> out(n);
  for (auto& b : out) b = {pos(rng), pos(rng), -1.0, len(rng), wid(rng), 1.6, yaw(rng)};
  return out;
}

void BM_BevIouMatrix(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const double extent = static_cast<double>(state.range(1));
  const auto a = random_boxes(n, extent, 1), b = random_boxes(n, extent, 2);
  for (auto _ : state) {
    auto m = lde::core::bev_iou_matrix(a, b);
    benchmark::DoNotOptimize(m.data());
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(n * n));
  state.SetLabel("pairs/s; extent " + std::to_string(state.range(1)) + " m");
}
BENCHMARK(BM_BevIouMatrix)->Args({1000, 102})->Args({1000, 10})->Unit(benchmark::kMillisecond);

void BM_RotatedNms(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const double extent = static_cast<double>(state.range(1));
  const auto boxes = random_boxes(n, extent, 3);
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<float> scores(n);
  for (auto& s : scores) s = u(rng);
  for (auto _ : state) {
    auto keep = lde::core::rotated_nms(boxes, scores);
    benchmark::DoNotOptimize(keep.data());
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(n));
  state.SetLabel("boxes/s; extent " + std::to_string(state.range(1)) + " m");
}
// 5000 boxes over a 102.4 m scene (~0.5 per m²: the dense pre-NMS output of an anchor head).
BENCHMARK(BM_RotatedNms)->Args({5000, 102})->Args({5000, 40})->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
