// PointPillars benchmarks: pillarization (points/s), inference (ms/frame: pillarize + forward +
// decode + NMS) and a training step (ms/step, batch of the profile) for the quick and paper
// profiles, on frames of the built-in `source` simulator (64-beam scans, ~65 k rays).
#include <benchmark/benchmark.h>
#include <dlfcn.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>

#include "lde/core/error.hpp"
#include "lde/data/open.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/cp_model.hpp"
#include "lde/nn/cp_sharing.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/pillars.hpp"
#include "lde/nn/pointpillars.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/torch_log.hpp"
#include "lde/nn/train.hpp"

namespace {

const lde::core::BevRange kRange{-51.2, 51.2, -51.2, 51.2};  // source / v2xsim (DESIGN §5)

/// Frame `i` of the built-in `source` simulator (generated on the fly, deterministic): the
/// learner's 64-beam scan and its ground truth in the learner's frame.
const lde::core::Frame& sim_frame(std::size_t i) {
  static const auto dataset = lde::data::open_dataset("sim:source", {});
  static std::map<std::size_t, lde::core::Frame> cache;
  auto it = cache.find(i);
  if (it == cache.end()) it = cache.emplace(i, dataset->frame(i)).first;
  return it->second;
}

const lde::core::PointCloud& sim_cloud(std::size_t i) { return sim_frame(i).agents.at(0).cloud; }

/// LibTorch's thread count for every benchmark: $LDE_BENCH_THREADS if set (e.g. 1 on a shared
/// machine, where a second thread that gets no core stalls the first at every parallel region),
/// else every hardware thread. Returns the count in use.
int set_bench_threads() {
  const char* e = std::getenv("LDE_BENCH_THREADS");
  if (e == nullptr) return lde::nn::set_torch_threads(0);
  char* end = nullptr;
  const long n = std::strtol(e, &end, 10);
  if (end == e || *end != '\0' || n < 1 || n > 1024) {
    throw lde::UsageError(std::string("LDE_BENCH_THREADS: '") + e + "' is not a thread count >= 1");
  }
  return lde::nn::set_torch_threads(static_cast<int>(n));
}

lde::nn::DetectorConfig profile(int which) {
  return lde::nn::load_profile(which == 0 ? "quick" : "paper");
}

/// Multiply-adds ×2 of one forward pass of the dense part (backbone and head convolutions) of a
/// profile on `grid`: 2·Cin·Cout·k²·H_out·W_out per convolution, 2·Cin·Cout·s²·H_in·W_in per
/// transposed convolution. The PFN (≈ 2·10·C₀ per point) is added from the point count.
double forward_flop(const lde::nn::DetectorConfig& c, const lde::nn::BevGrid& grid, double points) {
  const auto& b = c.backbone;
  double flop = 2.0 * 10 * c.pfn.out_channels * points;
  double h = grid.H, w = grid.W;
  int c_in = c.pfn.out_channels;
  for (std::size_t i = 0; i < b.layer_nums.size(); ++i) {
    const int ch = b.num_filters[i];
    h /= b.layer_strides[i];
    w /= b.layer_strides[i];
    flop += 2.0 * c_in * ch * 9 * h * w;
    flop += b.layer_nums[i] * 2.0 * ch * ch * 9 * h * w;
    const int s = b.upsample_strides[i];
    flop += 2.0 * ch * b.num_upsample_filters[i] * s * s * h * w;
    c_in = ch;
  }
  const double ho = grid.H / static_cast<double>(b.output_stride());
  const double wo = grid.W / static_cast<double>(b.output_stride());
  const double per_cell = static_cast<double>(c.anchor.rotations_rad.size()) * (1 + 7 + 2);
  flop += 2.0 * b.out_channels() * per_cell * ho * wo;
  return flop;
}

/// OpenBLAS's thread count (set_torch_threads keeps it at 1: LibTorch parallelises around it).
void set_blas_threads(int n) {
  using SetThreads = void (*)(int);
  if (auto* f = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) f(n);
}

/// The machine's dense matrix-multiply rate in this run: one large sgemm with OpenBLAS on every
/// core (the machine's best; the program itself runs OpenBLAS on one thread, see set_torch_threads):
/// the reference the models' GFLOP/s are compared with.
void BM_Matmul(benchmark::State& state) {
  const int threads = set_bench_threads();
  set_blas_threads(threads);
  const std::int64_t n = state.range(0);
  torch::manual_seed(0);
  const auto a = torch::randn({n, n}), b = torch::randn({n, n});
  auto c = torch::mm(a, b);  // warm-up
  for (auto _ : state) {
    torch::mm_out(c, a, b);
    benchmark::DoNotOptimize(c.data_ptr<float>());
  }
  set_blas_threads(1);
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * n * n * n * 1e-9 * static_cast<double>(state.iterations()),
                                                 benchmark::Counter::kIsRate);
  state.SetLabel("fp32 " + std::to_string(n) + "x" + std::to_string(n) + ", BLAS on " + std::to_string(threads) + " threads");
}

/// The backbone and head alone (scatter output in, head output out): the part whose GFLOP/s can
/// be compared with the matmul rate.
void BM_BackboneForward(benchmark::State& state) {
  set_bench_threads();
  const auto c = profile(static_cast<int>(state.range(0)));
  torch::manual_seed(0);
  lde::nn::PointPillars model(c);
  model->eval();
  const auto grid = lde::nn::pillar_grid(kRange, c);
  const auto pillars = lde::nn::pillarize(sim_cloud(2), grid, c.pillar);
  std::vector<lde::nn::Pillars> v{pillars};
  const auto batch = lde::nn::collate(v);
  torch::NoGradGuard no_grad;
  const auto spatial = model->encoder()->spatial_features(batch);
  for (auto _ : state) {
    auto out = model->dense_head->forward(model->backbone_2d->forward(spatial));
    benchmark::DoNotOptimize(out.cls.data_ptr<float>());
  }
  const double flop = forward_flop(c, grid, 0.0);
  state.counters["GFLOP/s"] = benchmark::Counter(flop * 1e-9 * static_cast<double>(state.iterations()),
                                                 benchmark::Counter::kIsRate);
  state.counters["GFLOP"] = flop * 1e-9;
  state.SetLabel(c.name + " backbone + head forward");
}

void BM_Pillarize(benchmark::State& state) {
  const auto c = profile(static_cast<int>(state.range(0)));
  const auto& cloud = sim_cloud(1);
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
  set_bench_threads();
  const auto c = profile(static_cast<int>(state.range(0)));
  torch::manual_seed(0);
  lde::nn::Detector det{lde::nn::PointPillars(c)};
  const auto& cloud = sim_cloud(2);
  (void)det.detect(cloud, kRange);  // warm-up (anchors, allocator)
  for (auto _ : state) {
    auto boxes = det.detect(cloud, kRange);
    benchmark::DoNotOptimize(boxes.data());
  }
  state.SetItemsProcessed(state.iterations());  // frames/s
  const auto grid = lde::nn::pillar_grid(kRange, c);
  const double kept = static_cast<double>(lde::nn::pillarize(cloud, grid, c.pillar).num_points());
  const double flop = forward_flop(c, grid, kept);
  state.counters["GFLOP/s"] = benchmark::Counter(flop * 1e-9 * static_cast<double>(state.iterations()),
                                                 benchmark::Counter::kIsRate);
  state.SetLabel(c.name + ", ms/frame = 1000 / items_per_second");
}

void BM_TrainStep(benchmark::State& state) {
  set_bench_threads();
  auto c = profile(static_cast<int>(state.range(0)));
  torch::manual_seed(0);
  lde::nn::PointPillars model(c);
  model->train();
  torch::optim::Adam opt(model->parameters(), torch::optim::AdamOptions(c.train.lr));
  const auto grid = lde::nn::pillar_grid(kRange, c);
  const auto anchors = lde::nn::make_anchors(grid, c);
  std::vector<lde::nn::Pillars> pillars;
  std::vector<lde::nn::AnchorTargets> targets;
  lde::eval::GroundTruthOptions gt;
  gt.range = kRange;
  for (int b = 0; b < c.train.batch_size; ++b) {
    const auto& f = sim_frame(10 + static_cast<std::size_t>(b));
    pillars.push_back(lde::nn::pillarize(f.agents.at(0).cloud, grid, c.pillar));
    targets.push_back(lde::nn::assign_targets(anchors, lde::eval::learner_ground_truth(f, gt), {}, c));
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
  // Training ≈ 3 forward passes (forward, gradients of the inputs and of the weights).
  double points = 0;
  for (const auto& p : pillars) points += static_cast<double>(p.point_pillar.size());
  const double flop = 3.0 * forward_flop(c, grid, points / static_cast<double>(pillars.size())) * c.train.batch_size;
  state.counters["GFLOP/s"] = benchmark::Counter(flop * 1e-9 * static_cast<double>(state.iterations()),
                                                 benchmark::Counter::kIsRate);
  state.SetLabel(c.name + " batch " + std::to_string(c.train.batch_size) +
                 ", ms/step = 1000 / items_per_second (forward, loss, backward, Adam)");
}

void BM_TargetAssignment(benchmark::State& state) {
  const auto c = profile(static_cast<int>(state.range(0)));
  const auto anchors = lde::nn::make_anchors(lde::nn::pillar_grid(kRange, c), c);
  lde::eval::GroundTruthOptions gt;
  gt.range = kRange;
  const auto boxes = lde::eval::learner_ground_truth(sim_frame(3), gt);
  for (auto _ : state) {
    auto t = lde::nn::assign_targets(anchors, boxes, {}, c);
    benchmark::DoNotOptimize(t.num_positive);
  }
  state.SetItemsProcessed(state.iterations());  // frames/s
  state.SetLabel(c.name + ", " + std::to_string(boxes.size()) + " boxes");
}

/// The first `v2xsim` test frame with 5 agents (the learner and 4 CAVs).
const lde::core::Frame& five_agent_frame() {
  static const lde::core::Frame frame = [] {
    const auto dataset = lde::data::open_dataset("sim:v2xsim", {});
    for (std::size_t i : dataset->split("test")) {
      lde::core::Frame f = dataset->frame(i);
      if (f.agents.size() == 5) return f;
    }
    throw lde::Error("bench_nn: no v2xsim test frame with 5 agents");
  }();
  return frame;
}

/// CP inference for one frame with 5 agents (encode all, utility maps, projection, attention
/// fusion, decoder, NMS); argument 1: through the greedy planner under T = 300 ms (plan, encode,
/// decode the packets).
void BM_CpInference(benchmark::State& state) {
  set_bench_threads();
  torch::manual_seed(0);
  lde::nn::CpDetector det(lde::nn::CooperativeModel(profile(0), lde::nn::FusionOptions{}));
  const auto& frame = five_agent_frame();
  lde::comm::SharingOptions so;
  so.budget_ms = 300.0;
  lde::nn::FeatureSharing sharing(so, lde::comm::ChannelOptions{});
  const lde::nn::SharingHook hook = state.range(0) ? sharing.hook() : lde::nn::SharingHook{};
  (void)det.detect(frame, kRange, hook);  // warm-up
  for (auto _ : state) {
    auto boxes = det.detect(frame, kRange, hook);
    benchmark::DoNotOptimize(boxes.data());
  }
  state.SetItemsProcessed(state.iterations());  // frames/s
  state.SetLabel(std::string("quick, 5 agents, ") + (state.range(0) ? "greedy T=300 ms" : "share all") +
                 ", ms/frame = 1000 / items_per_second");
}

}  // namespace

// Argument 0: quick, 1: paper.
// Rates (GFLOP/s, items/s) over wall time: the work runs on LibTorch's threads.
BENCHMARK(BM_Matmul)->Arg(2048)->Unit(benchmark::kMillisecond)->MinTime(2.0)->UseRealTime();
BENCHMARK(BM_BackboneForward)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->MinTime(2.0)->UseRealTime();
BENCHMARK(BM_Pillarize)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_TargetAssignment)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Inference)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->MinTime(2.0)->UseRealTime();
BENCHMARK(BM_CpInference)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->MinTime(3.0);
BENCHMARK(BM_TrainStep)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->MinTime(3.0)->UseRealTime();

// BENCHMARK_MAIN, after routing LibTorch's own output (glog, c10 warnings) into lde::log().
int main(int argc, char** argv) {
  lde::nn::init_torch_logging();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
