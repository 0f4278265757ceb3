// PointPillars benchmarks: pillarization (points/s), inference (ms/frame: pillarize + forward +
// decode + NMS) and a training step (ms/step, batch of the profile) for the quick and paper
// profiles, on frames of the built-in `source` simulator (64-beam scans, ~65 k rays).
// LDE_BENCH_THREADS=N: LibTorch threads; LDE_BENCH_OPS=1 (or =shapes): where the time goes, per
// LibTorch operator (see OpProfile).
#include <benchmark/benchmark.h>
#include <dlfcn.h>
#include <torch/csrc/autograd/profiler_legacy.h>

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

const lde::core::BevRange kRange{-51.2, 51.2, -51.2, 51.2};  // source / v2xsim (docs/simulator.md)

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

/// $LDE_BENCH_OPS=1: each benchmark's timed loop runs under LibTorch's profiler, and the operators'
/// time (self and total, ms per iteration, on the calling thread: forward, and backward, which
/// LibTorch's engine runs on the caller for CPU tensors) is printed after it, the 25 largest by
/// self time ($LDE_BENCH_OPS=shapes: per operator and input shapes). The profiler's own cost (a few
/// µs per operator) is in the figures: use it to see where the time goes, not to time.
class OpProfile {
 public:
  OpProfile() {
    const char* e = std::getenv("LDE_BENCH_OPS");
    if (e == nullptr || (std::string(e) != "1" && std::string(e) != "shapes")) return;
    shapes_ = std::string(e) == "shapes";
    guard_ = std::make_unique<torch::autograd::profiler::TLSLegacyProfilerGuard>(
        torch::profiler::impl::ProfilerConfig(torch::profiler::impl::ProfilerState::CPU, shapes_),
        [this](const torch::autograd::profiler::thread_event_lists& lists) { summarise(lists); });
  }
  /// Prints the table for `iterations` iterations of the loop.
  void finish(benchmark::IterationCount iterations, const std::string& label) {
    if (!guard_) return;
    iterations_ = static_cast<double>(iterations);
    label_ = label;
    guard_.reset();
  }

 private:
  struct Op {
    double self_us = 0, total_us = 0;
    std::int64_t calls = 0;
  };
  void summarise(const torch::autograd::profiler::thread_event_lists& lists) {
    using Kind = torch::autograd::profiler::EventKind;
    std::map<std::string, Op> ops;
    for (const auto& list : lists) {
      struct Open {
        const torch::autograd::profiler::LegacyEvent* push;
        double children_us;
      };
      std::vector<Open> stack;
      for (const auto& ev : list) {
        if (ev.kind() == Kind::PushRange) {
          stack.push_back({&ev, 0.0});
        } else if (ev.kind() == Kind::PopRange && !stack.empty()) {
          const Open open = stack.back();
          stack.pop_back();
          const double us = open.push->cpuElapsedUs(ev);
          std::string key = open.push->name();
          if (shapes_) {
            for (const auto& shape : open.push->shapes()) {
              key += " [";
              for (std::size_t d = 0; d < shape.size(); ++d) {
                if (d > 0) key += ',';
                key += std::to_string(shape[d]);
              }
              key += "]";
            }
          }
          Op& op = ops[key];
          op.self_us += us - open.children_us;
          op.total_us += us;
          ++op.calls;
          if (!stack.empty()) stack.back().children_us += us;
        }
      }
    }
    std::vector<std::pair<std::string, Op>> sorted(ops.begin(), ops.end());
    std::sort(sorted.begin(), sorted.end(),
              [](const auto& a, const auto& b) { return a.second.self_us > b.second.self_us; });
    double self_sum = 0;
    for (const auto& [name, op] : sorted) self_sum += op.self_us;
    const double n = std::max(iterations_, 1.0);
    std::fprintf(stderr,
                 "\n%s: operators, ms per iteration (%.0f iterations; self time sums to %.2f ms)\n",
                 label_.c_str(), n, self_sum / n / 1000.0);
    std::fprintf(stderr, "%-90s %10s %10s %8s\n", "operator", "self", "total", "calls");
    for (std::size_t i = 0; i < sorted.size() && i < 25; ++i) {
      const auto& [name, op] = sorted[i];
      std::fprintf(stderr, "%-90.90s %10.3f %10.3f %8.1f\n", name.c_str(), op.self_us / n / 1000.0,
                   op.total_us / n / 1000.0, static_cast<double>(op.calls) / n);
    }
    for (const auto& [name, op] : sorted) {  // the benchmark's own scopes (RECORD_USER_SCOPE)
      if (name.rfind("step: ", 0) == 0)
        std::fprintf(stderr, "%-90.90s %10s %10.3f\n", name.c_str(), "", op.total_us / n / 1000.0);
    }
  }
  std::unique_ptr<torch::autograd::profiler::TLSLegacyProfilerGuard> guard_;
  bool shapes_ = false;
  double iterations_ = 0;
  std::string label_;
};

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
  OpProfile ops;
  for (auto _ : state) {
    auto out = model->dense_head->forward(model->backbone_2d->forward(spatial));
    benchmark::DoNotOptimize(out.cls.data_ptr<float>());
  }
  ops.finish(state.iterations(), "BM_BackboneForward/" + std::to_string(state.range(0)));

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
  OpProfile ops;
  for (auto _ : state) {
    auto boxes = det.detect(cloud, kRange);
    benchmark::DoNotOptimize(boxes.data());
  }
  ops.finish(state.iterations(), "BM_Inference/" + std::to_string(state.range(0)));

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
  OpProfile ops;
  for (auto _ : state) {
    opt.zero_grad();
    lde::nn::LossBreakdown loss;
    {
      RECORD_USER_SCOPE("step: forward and loss");
      loss = lde::nn::detection_loss(model->forward(batch), tg, c.loss);
    }
    {
      RECORD_USER_SCOPE("step: backward");
      loss.total.backward();
    }
    {
      RECORD_USER_SCOPE("step: clip and Adam");
      torch::nn::utils::clip_grad_norm_(model->parameters(), c.train.grad_clip_norm);
      opt.step();
    }
    benchmark::DoNotOptimize(loss.total.item<double>());
  }
  ops.finish(state.iterations(), "BM_TrainStep/" + std::to_string(state.range(0)));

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
  OpProfile ops;
  for (auto _ : state) {
    auto boxes = det.detect(frame, kRange, hook);
    benchmark::DoNotOptimize(boxes.data());
  }
  ops.finish(state.iterations(), "BM_CpInference/" + std::to_string(state.range(0)));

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
BENCHMARK(BM_CpInference)
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->MinTime(3.0)
    ->UseRealTime();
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
