// AP evaluation over a test split (issue 2 benchmark): 1000 frames × 100 detections.
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "lde/eval/ap.hpp"

namespace {

std::vector<lde::eval::EvalFrame> make_frames(std::size_t n_frames, std::size_t n_det,
                                              std::size_t n_gt) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> pos(-51.2, 51.2), yaw(-3.14159, 3.14159), noise(-0.6, 0.6);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<lde::eval::EvalFrame> frames(n_frames);
  for (auto& f : frames) {
    for (std::size_t i = 0; i < n_gt; ++i)
      f.gt.push_back({pos(rng), pos(rng), -1.0, 4.5, 1.9, 1.6, yaw(rng)});
    for (std::size_t i = 0; i < n_det; ++i) {
      lde::core::Box3D b;
      if (i < n_gt && u(rng) < 0.8) {  // a noisy hit
        b = f.gt[i];
        b.x += noise(rng);
        b.y += noise(rng);
        b.yaw += 0.2 * noise(rng);
      } else {  // a false positive
        b = {pos(rng), pos(rng), -1.0, 4.5, 1.9, 1.6, yaw(rng)};
      }
      f.detections.push_back(b);
      f.scores.push_back(u(rng));
    }
  }
  return frames;
}

void BM_EvaluateAp(benchmark::State& state) {
  const auto frames = make_frames(1000, static_cast<std::size_t>(state.range(0)),
                                  static_cast<std::size_t>(state.range(1)));
  lde::eval::EvalOptions opt;  // AP@0.3/0.5/0.7, overall + 3 distance bands
  for (auto _ : state) {
    auto r = lde::eval::evaluate(frames, opt);
    benchmark::DoNotOptimize(r.overall.thresholds.data());
  }
  state.SetItemsProcessed(state.iterations() * 1000 * state.range(0));
  state.SetLabel("detections/s; 1000 frames, " + std::to_string(state.range(1)) + " GT/frame");
}
BENCHMARK(BM_EvaluateAp)->Args({100, 40})->Args({100, 100})->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
