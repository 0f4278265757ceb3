// Feature sharing: selection time (goal ≤ 1 ms for 5 CAVs on a 256×256 grid with 4×4 cells) and
// packet encode/decode throughput.
#include <benchmark/benchmark.h>

#include "lde/comm/packet.hpp"
#include "lde/comm/sharing.hpp"
#include "lde/comm/synthetic.hpp"

namespace lc = lde::comm;

namespace {

const lc::SyntheticScene& scene(bool features) {
  static const lc::SyntheticScene plain = [] {
    lc::SyntheticOptions o;  // 256×256 at 0.4 m, 5 CAVs, C = 64
    return lc::make_synthetic_scene(o, 1);
  }();
  static const lc::SyntheticScene with_features = [] {
    lc::SyntheticOptions o;
    o.features = true;
    o.cavs = 1;
    return lc::make_synthetic_scene(o, 2);
  }();
  return features ? with_features : plain;
}

// Args: policy index, budget as a percentage of what `full` needs.
void BM_Select(benchmark::State& state) {
  const auto policy = lc::policy_names()[state.range(0)];
  const auto in = scene(false).inputs();
  lc::SharingOptions o;
  o.policy = "full";
  const double full_s = lc::select_features(in, o).latency_used_s;
  o.policy = policy;
  o.budget_ms = state.range(1) / 100.0 * full_s * 1e3;
  std::size_t cells = 0;
  for (auto _ : state) {
    auto r = lc::select_features(in, o);
    cells = r.cells_sent;
    benchmark::DoNotOptimize(r);
  }
  state.SetItemsProcessed(state.iterations());
  state.SetLabel(policy);
  state.counters["cells_sent"] = static_cast<double>(cells);
  state.counters["budget_ms"] = o.budget_ms;
}
BENCHMARK(BM_Select)
    ->ArgsProduct({{0, 1, 2, 3}, {30}})
    ->Args({0, 100})
    ->Args({0, 5})
    ->Unit(benchmark::kMillisecond);

// The fixed 300 ms budget of the paper (which this synthetic traffic does not exhaust at C = 64).
void BM_SelectGreedyPaperBudget(benchmark::State& state) {
  const auto in = scene(false).inputs();
  lc::SharingOptions o;  // greedy, T = 300 ms
  for (auto _ : state) benchmark::DoNotOptimize(lc::select_features(in, o));
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SelectGreedyPaperBudget)->Unit(benchmark::kMillisecond);

// Real sigmoid maps are never 0: with a confidence floor U(0, 0.05) on every grid the gap is
// positive on about half of them, and most (CAV, cell) pairs become candidates.
void BM_SelectGreedyBackground(benchmark::State& state) {
  static const lc::SyntheticScene s = [] {
    lc::SyntheticOptions o;
    o.background = 0.05;
    return lc::make_synthetic_scene(o, 1);
  }();
  const auto in = s.inputs();
  lc::SharingOptions o;
  o.budget_ms = static_cast<double>(state.range(0));
  std::size_t cells = 0;
  for (auto _ : state) {
    auto r = lc::select_features(in, o);
    cells = r.cells_sent;
    benchmark::DoNotOptimize(r);
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["cells_sent"] = static_cast<double>(cells);
}
BENCHMARK(BM_SelectGreedyBackground)->Arg(100)->Arg(300)->Unit(benchmark::kMillisecond);

// Worst case, not realistic: every grid of every CAV has a positive gap (uniform noise), so all
// 5 × 4096 (CAV, cell) pairs are candidates.
void BM_SelectGreedyDense(benchmark::State& state) {
  static const auto maps = [] {
    std::vector<std::vector<float>> m(6, std::vector<float>(256 * 256));
    std::uint64_t x = 12345;
    for (auto& v : m)
      for (auto& f : v) {
        x = x * 6364136223846793005ULL + 1442695040888963407ULL;
        f = static_cast<float>(x >> 40) / static_cast<float>(1 << 24);
      }
    for (auto& f : m[0]) f *= 0.1f;  // the learner is unsure everywhere
    return m;
  }();
  lc::SharingInputs in;
  in.grid_h = in.grid_w = 256;
  in.channels = 64;
  in.ego_utility = maps[0];
  for (int k = 1; k <= 5; ++k) in.cavs.push_back({k, 5e8 + 1e8 * k, maps[k], {}});
  lc::SharingOptions o;
  std::size_t cells = 0;
  for (auto _ : state) {
    auto r = lc::select_features(in, o);
    cells = r.cells_sent;
    benchmark::DoNotOptimize(r);
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["cells_sent"] = static_cast<double>(cells);
}
BENCHMARK(BM_SelectGreedyDense)->Unit(benchmark::kMillisecond);

// One CAV's packet with half of the 4096 cells, C = 64: 8.4 MB of fp32 features.
std::vector<std::uint32_t> half_cells() {
  std::vector<std::uint32_t> c;
  for (std::uint32_t k = 0; k < 64 * 64; k += 2) c.push_back(k);
  return c;
}

lc::PacketHeader header(lc::FeatureDtype dt) { return {1, 7, 256, 256, 64, 4, 4, dt}; }

void BM_Encode(benchmark::State& state) {
  const auto dt = static_cast<lc::FeatureDtype>(state.range(0));
  const auto& s = scene(true);
  const auto cells = half_cells();
  std::size_t bytes = 0;
  for (auto _ : state) {
    auto p = lc::encode_features(header(dt), s.cav_features[0], cells);
    bytes = p.size();
    benchmark::DoNotOptimize(p.data());
  }
  // Rate in packet bytes (what goes on the wire).
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * bytes));
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * cells.size()));
  state.SetLabel(std::string(lc::to_string(dt)));
}
BENCHMARK(BM_Encode)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

void BM_Decode(benchmark::State& state) {
  const auto dt = static_cast<lc::FeatureDtype>(state.range(0));
  const auto& s = scene(true);
  const auto cells = half_cells();
  const auto packet = lc::encode_features(header(dt), s.cav_features[0], cells);
  for (auto _ : state) {
    auto p = lc::decode_features(packet);
    benchmark::DoNotOptimize(p.values.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * packet.size()));
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * cells.size()));
  state.SetLabel(std::string(lc::to_string(dt)));
}
BENCHMARK(BM_Decode)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// Decode + scatter into a dense C×H×W buffer: what the learner does per CAV.
void BM_DecodeScatter(benchmark::State& state) {
  const auto& s = scene(true);
  const auto cells = half_cells();
  const auto packet = lc::encode_features(header(lc::FeatureDtype::fp32), s.cav_features[0], cells);
  std::vector<float> dense(64 * 256 * 256);
  std::vector<std::uint8_t> mask(256 * 256);
  for (auto _ : state) {
    const auto p = lc::decode_features(packet);
    lc::scatter_features(p, dense, mask);
    benchmark::DoNotOptimize(dense.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * packet.size()));
}
BENCHMARK(BM_DecodeScatter)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
