// PointPillars benchmarks: pillarization (points/s), inference (ms/frame: pillarize + forward +
// decode + NMS) and a training step (ms/step, batch of the profile) for the quick and paper
// profiles, on a cloud shaped like a 64-beam scan (ground rings plus vehicle-sized clusters).
#include <benchmark/benchmark.h>

#include <cmath>
#include <filesystem>
#include <random>

#include "lde/nn/config.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/pillars.hpp"
#include "lde/nn/pointpillars.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/train.hpp"

namespace {

const lde::core::BevRange kRange{-51.2, 51.2, -51.2, 51.2};  // source / v2xsim (DESIGN §5)

lde::core::PointCloud scan_like_cloud(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  lde::core::PointCloud c;
  // 64 beams × 1024 azimuth steps; lower beams hit the ground, upper ones walls or nothing.
  for (int beam = 0; beam < 64; ++beam) {
    const double elev = (2.0 - beam * (26.9 / 63)) * std::numbers::pi / 180;
    for (int a = 0; a < 1024; ++a) {
      const double az = 2 * std::numbers::pi * a / 1024;
      double r = elev < -0.01 ? 1.9 / std::tan(-elev) : 20 + 60 * u(rng);
      if (u(rng) < 0.15) r = 5 + 40 * u(rng);  // an object in front
      if (r > 120 || u(rng) < 0.05) continue;
      const double z = 1.9 + r * std::tan(elev);
      c.push_back(float(r * std::cos(az)), float(r * std::sin(az)), float(std::max(-0.2, z) - 1.9),
                  float(u(rng)));
    }
  }
  return c;
}

lde::nn::DetectorConfig profile(int which) {
  return lde::nn::load_profile(which == 0 ? "quick" : "paper");
}

void BM_Pillarize(benchmark::State& state) {
  const auto c = profile(static_cast<int>(state.range(0)));
  const auto cloud = scan_like_cloud(1);
  const auto grid = lde::nn::pillar_grid(kRange, c);
  std::size_t pillars = 0;
  for (auto _ : state) {
    auto p = lde::nn::pillarize(cloud, grid, c.pillar);
    pillars = p.num_pillars();
    benchmark::DoNotOptimize(p.point_features.data());
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(cloud.size()));
  state.counters["points"] = static_cast<double>(cloud.size());
  state.counters["pillars"] = static_cast<double>(pillars);
  state.SetLabel(c.name);
}

void BM_Inference(benchmark::State& state) {
  lde::nn::set_torch_threads(0);
  const auto c = profile(static_cast<int>(state.range(0)));
  torch::manual_seed(0);
  lde::nn::Detector det(lde::nn::PointPillars(c));
  const auto cloud = scan_like_cloud(2);
  (void)det.detect(cloud, kRange);  // warm-up (anchors, allocator)
  for (auto _ : state) {
    auto boxes = det.detect(cloud, kRange);
    benchmark::DoNotOptimize(boxes.data());
  }
  state.SetItemsProcessed(state.iterations());  // frames/s
  state.SetLabel(c.name + ", ms/frame = 1000 / items_per_second");
}

void BM_TrainStep(benchmark::State& state) {
  lde::nn::set_torch_threads(0);
  auto c = profile(static_cast<int>(state.range(0)));
  torch::manual_seed(0);
  lde::nn::PointPillars model(c);
  model->train();
  torch::optim::Adam opt(model->parameters(), torch::optim::AdamOptions(c.train.lr));
  const auto grid = lde::nn::pillar_grid(kRange, c);
  const auto anchors = lde::nn::make_anchors(grid, c);
  std::vector<lde::nn::Pillars> pillars;
  std::vector<lde::nn::AnchorTargets> targets;
  std::vector<lde::core::Box3D> boxes;
  for (int i = 0; i < 12; ++i) boxes.push_back({-40.0 + 7 * i, 3.0 * (i % 5) - 6, -1.15, 4.4, 1.85, 1.5, 0.3 * i});
  for (int b = 0; b < c.train.batch_size; ++b) {
    pillars.push_back(lde::nn::pillarize(scan_like_cloud(10 + b), grid, c.pillar));
    targets.push_back(lde::nn::assign_targets(anchors, boxes, {}, c));
  }
  const auto batch = lde::nn::collate(pillars);
  const auto tg = lde::nn::stack_targets(targets);
  for (auto _ : state) {
    opt.zero_grad();
    auto loss = lde::nn::detection_loss(model->forward(batch), tg, c.loss);
    loss.total.backward();
    torch::nn::utils::clip_grad_norm_(model->parameters(), c.train.grad_clip_norm);
    opt.step();
    benchmark::DoNotOptimize(loss.total.item<double>());
  }
  state.SetItemsProcessed(state.iterations());  // steps/s
  state.SetLabel(c.name + " batch " + std::to_string(c.train.batch_size) +
                 ", ms/step = 1000 / items_per_second (forward, loss, backward, Adam)");
}

void BM_TargetAssignment(benchmark::State& state) {
  const auto c = profile(static_cast<int>(state.range(0)));
  const auto anchors = lde::nn::make_anchors(lde::nn::pillar_grid(kRange, c), c);
  std::vector<lde::core::Box3D> boxes;
  for (int i = 0; i < 30; ++i) boxes.push_back({-45.0 + 3 * i, 2.0 * (i % 7) - 7, -1.15, 4.4, 1.85, 1.5, 0.2 * i});
  for (auto _ : state) {
    auto t = lde::nn::assign_targets(anchors, boxes, {}, c);
    benchmark::DoNotOptimize(t.num_positive);
  }
  state.SetItemsProcessed(state.iterations());  // frames/s
  state.SetLabel(c.name + ", 30 boxes");
}

}  // namespace

// Argument 0: quick, 1: paper.
BENCHMARK(BM_Pillarize)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_TargetAssignment)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Inference)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_TrainStep)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->MinTime(3.0);

BENCHMARK_MAIN();
