#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <set>

#include "lde/comm/sharing.hpp"
#include "lde/comm/synthetic.hpp"
#include "lde/core/error.hpp"

namespace lc = lde::comm;

namespace {

// A small random scene: 1–5 CAVs, ragged grids, random channel count.
lc::SyntheticScene small_scene(std::mt19937& gen, bool features, int cavs = -1) {
  lc::SyntheticOptions o;
  std::uniform_int_distribution<int> side(9, 40), nc(1, 5), ch(1, 8);
  o.grid_h = side(gen);
  o.grid_w = side(gen);
  o.res_m = 1.6;
  o.cavs = cavs > 0 ? cavs : nc(gen);
  o.channels = ch(gen);
  o.features = features;
  o.objects_mean = 60.0;  // per (102.4 m)²: ~1–20 objects on these 14–64 m grids
  o.clutter_mean = 20.0;
  return lc::make_synthetic_scene(o, gen());
}

// Latency of what share_features really put on the wire: Σ_i encoded bytes · 8 / R_i, CAV order.
double wire_seconds(const lc::SharingInputs& in, const lc::SelectionResult& r, bool with_requests) {
  double s = 0.0;
  for (std::size_t k = 0; k < r.cavs.size(); ++k) {
    const auto& c = r.cavs[k];
    const std::size_t bytes = c.packet_bytes + (with_requests ? c.request_bytes : 0);
    if (bytes > 0) s += static_cast<double>(bytes) * 8.0 / in.cavs[k].rate_bps;
  }
  return s;
}

double full_latency_s(const lc::SharingInputs& in, lc::SharingOptions o) {
  o.policy = "full";
  return lc::select_features(in, o).latency_used_s;
}

}  // namespace

TEST(Sharing, BudgetHoldsForTheEncodedPackets) {
  std::mt19937 gen(10);
  int binding = 0;
  for (int it = 0; it < 120; ++it) {
    const auto scene = small_scene(gen, /*features=*/true);
    const auto in = scene.inputs();
    lc::SharingOptions o;
    o.dtype = it % 2 ? lc::FeatureDtype::fp16 : lc::FeatureDtype::fp32;
    o.cell_h = 1 + it % 5;
    o.cell_w = 1 + (it / 5) % 5;
    o.count_requests_in_budget = it % 3 == 0;
    o.seed = it;
    std::uniform_real_distribution<double> frac(0.0, 1.2);
    o.budget_ms = frac(gen) * full_latency_s(in, o) * 1e3;
    for (const char* policy : {"greedy", "random", "where2comm"}) {
      o.policy = policy;
      const auto shared = lc::share_features(in, o);
      const auto& r = shared.selection;
      // share_features has already checked that each encoded packet has the planned size; here
      // the budget is checked against those sizes.
      const double wire = wire_seconds(in, r, o.count_requests_in_budget);
      EXPECT_TRUE(lc::within_budget(wire, o.budget_ms / 1e3))
          << policy << " instance " << it << ": " << wire;
      EXPECT_EQ(wire, r.latency_used_s) << policy;
      binding += std::string(policy) == "greedy" && r.latency_used_s > 0.8 * o.budget_ms / 1e3;
    }
  }
  EXPECT_GT(binding, 20);  // the budget really constrains most instances
}

TEST(Sharing, ExclusiveCellsAndNoZeroUtility) {
  std::mt19937 gen(11);
  for (int it = 0; it < 150; ++it) {
    const auto scene = small_scene(gen, false);
    const auto in = scene.inputs();
    lc::SharingOptions o;
    o.cell_h = o.cell_w = 1 + it % 6;
    o.seed = it;
    o.budget_ms = 0.5 * full_latency_s(in, o) * 1e3;
    const lc::CellPartition part(in.grid_h, in.grid_w, o.cell_h, o.cell_w);
    const auto util = lc::cav_cell_utilities(in, part);
    for (const char* policy : {"greedy", "random", "full"}) {
      for (bool positive_only : {false, true}) {
        o.policy = policy;
        o.random_positive_only = positive_only;
        const auto r = lc::select_features(in, o);
        std::vector<int> owners(part.cells(), 0);
        for (std::size_t k = 0; k < r.cavs.size(); ++k) {
          for (std::uint32_t c : r.cavs[k].cells) {
            ++owners[c];
            if (std::string(policy) != "random" || positive_only) {
              EXPECT_GT(util[k][c], 0.0) << policy << ": zero-utility cell " << c << " sent";
            }
          }
          EXPECT_TRUE(std::is_sorted(r.cavs[k].cells.begin(), r.cavs[k].cells.end()));
        }
        for (std::uint32_t c = 0; c < part.cells(); ++c)
          EXPECT_LE(owners[c], 1) << policy << " cell " << c;
      }
    }
  }
}

TEST(Sharing, FullTakesEveryPositiveCellFromItsBestCav) {
  std::mt19937 gen(12);
  for (int it = 0; it < 100; ++it) {
    const auto scene = small_scene(gen, false);
    const auto in = scene.inputs();
    lc::SharingOptions o;
    o.policy = "full";
    o.budget_ms = 0.0;  // ignored: full is T = ∞
    const auto r = lc::select_features(in, o);
    const lc::CellPartition part(in.grid_h, in.grid_w, o.cell_h, o.cell_w);
    const auto util = lc::cav_cell_utilities(in, part);
    std::vector<int> from(part.cells(), -1);
    for (std::size_t k = 0; k < r.cavs.size(); ++k)
      for (std::uint32_t c : r.cavs[k].cells) from[c] = static_cast<int>(k);
    double total = 0;
    for (std::uint32_t c = 0; c < part.cells(); ++c) {
      int best = -1;
      double u = 0.0;
      for (std::size_t k = 0; k < util.size(); ++k)
        if (util[k][c] > u) u = util[k][c], best = static_cast<int>(k);
      EXPECT_EQ(from[c], best) << "cell " << c;
      total += u;
    }
    EXPECT_NEAR(r.utility_captured, total, 1e-9);
    EXPECT_NEAR(r.utility_available, total, 1e-9);
    EXPECT_TRUE(std::isinf(r.budget_s));
  }
}

TEST(Sharing, GreedyIsExactForOneCavWithEqualCells) {
  // One CAV, grid a multiple of the cell: every cell costs the same and the header is paid
  // once whatever is sent, so the best selection is the n largest gaps — what greedy takes.
  std::mt19937 gen(13);
  for (int it = 0; it < 100; ++it) {
    lc::SyntheticOptions so;
    so.grid_h = 4 * (3 + it % 5);
    so.grid_w = 4 * (2 + it % 7);
    so.cavs = 1;
    so.channels = 1 + it % 4;
    so.res_m = 1.6;
    const auto scene = lc::make_synthetic_scene(so, it);
    const auto in = scene.inputs();
    lc::SharingOptions o;
    std::uniform_real_distribution<double> frac(0.05, 1.0);
    o.budget_ms = frac(gen) * full_latency_s(in, o) * 1e3;
    const auto r = lc::select_features(in, o);
    const auto inst = lc::build_instance(in, o);
    EXPECT_NEAR(r.utility_captured, lc::exact_mckp(inst).value, 1e-9) << it;
    o.policy = "random";
    for (std::uint64_t s = 0; s < 5;
         ++s) {  // here greedy is optimal, so it beats every random draw
      o.seed = s;
      EXPECT_GE(r.utility_captured + 1e-12, lc::select_features(in, o).utility_captured);
    }
  }
}

TEST(Sharing, GreedyBeatsRandomInTheAggregate) {
  // Per instance greedy ≥ random need not hold in general (Mckp.GreedyCanLoseToAnotherOrder);
  // over many instances and seeds it must, by a wide margin on sparse utility maps.
  std::mt19937 gen(14);
  double greedy_sum = 0, random_sum = 0, random_pos_sum = 0;
  int wins = 0, n = 0;
  for (int it = 0; it < 150; ++it) {
    const auto scene = small_scene(gen, false);
    const auto in = scene.inputs();
    lc::SharingOptions o;
    o.budget_ms = 0.3 * full_latency_s(in, o) * 1e3;
    const double g = lc::select_features(in, o).utility_captured;
    o.policy = "random";
    o.seed = it;
    const double rnd = lc::select_features(in, o).utility_captured;
    o.random_positive_only = true;
    const double rnd_pos = lc::select_features(in, o).utility_captured;
    greedy_sum += g;
    random_sum += rnd;
    random_pos_sum += rnd_pos;
    wins += g >= rnd_pos;
    ++n;
  }
  EXPECT_GT(greedy_sum, random_pos_sum);
  EXPECT_GT(random_pos_sum,
            random_sum);  // drawing among useful cells only is the stronger baseline
  EXPECT_GT(greedy_sum, 1.3 * random_pos_sum);
  EXPECT_GE(wins, n * 9 / 10);
}

TEST(Sharing, RandomIsSeeded) {
  std::mt19937 gen(15);
  const auto scene = small_scene(gen, false, 3);
  auto in = scene.inputs();
  lc::SharingOptions o;
  o.policy = "random";
  o.budget_ms = 0.3 * full_latency_s(in, o) * 1e3;
  o.seed = 1;
  const auto a = lc::select_features(in, o);
  const auto b = lc::select_features(in, o);
  o.seed = 2;
  const auto c = lc::select_features(in, o);
  bool same = true, differ = false;
  for (std::size_t k = 0; k < a.cavs.size(); ++k) {
    same = same && a.cavs[k].cells == b.cavs[k].cells;
    differ = differ || a.cavs[k].cells != c.cavs[k].cells;
  }
  EXPECT_TRUE(same);
  EXPECT_TRUE(differ);
}

TEST(Sharing, Where2commSmoothingMatchesDirectConvolution) {
  std::mt19937 gen(16);
  std::uniform_real_distribution<float> u(0, 1);
  const int H = 7, W = 9;
  std::vector<float> m(H * W);
  for (auto& v : m) v = u(gen);
  const auto s = lc::where2comm_smooth(m, H, W, 5, 1.0);
  for (int j = 0; j < H; ++j)
    for (int k = 0; k < W; ++k) {
      double ref = 0;
      for (int dy = -2; dy <= 2; ++dy)
        for (int dx = -2; dx <= 2; ++dx) {
          const int y = j + dy, x = k + dx;
          if (y < 0 || y >= H || x < 0 || x >= W) continue;  // zero padding
          ref += std::exp(-(dx * dx + dy * dy) / 2.0) / (2 * std::numbers::pi) * m[y * W + x];
        }
      EXPECT_NEAR(s[j * W + k], ref, 1e-5);
    }
}

TEST(Sharing, Where2commSendsConfidentCellsMostConfidentFirst) {
  // One CAV, 8×8 grid, 4×4 cells: a confident blob in cell 0, a weaker one in cell 3, nothing in
  // cells 1 and 2 (below the threshold after smoothing).
  const int H = 8, W = 8;
  std::vector<float> ego(H * W, 0.0f), cav(H * W, 0.0f);
  cav[1 * W + 1] = 0.9f;
  cav[6 * W + 6] = 0.4f;
  lc::SharingInputs in;
  in.grid_h = H;
  in.grid_w = W;
  in.channels = 2;
  in.ego_utility = ego;
  in.cavs.push_back({1, 1e8, cav, {}});
  lc::SharingOptions o;
  o.policy = "where2comm";
  o.budget_ms = INFINITY;
  auto r = lc::select_features(in, o);
  // The 0.9 blob spreads 0.9·e^(−r²/2)/(2π) into the neighbouring cells: (1,1) → cell 1 via
  // columns 4..5 at distance ≥ 3: 0.9·e^(−4.5)/(2π) = 0.0016 < 0.01; so only cells 0 and 3.
  EXPECT_EQ(r.cavs[0].cells, (std::vector<std::uint32_t>{0, 3}));
  // Budget for one cell (header + one block): the 0.9 cell wins.
  const lc::PacketCost cost{2, lc::FeatureDtype::fp32};
  o.budget_ms = (lc::kFeatureHeaderBytes + cost.feature_cell_bytes(16)) * 8.0 / 1e8 * 1e3;
  r = lc::select_features(in, o);
  EXPECT_EQ(r.cavs[0].cells, (std::vector<std::uint32_t>{0}));
  EXPECT_TRUE(lc::within_budget(r.latency_used_s, o.budget_ms / 1e3));
  o.where2comm_threshold = 0.5;
  o.budget_ms = INFINITY;
  EXPECT_EQ(lc::select_features(in, o).cavs[0].cells,
            (std::vector<std::uint32_t>{}));  // 0.9/(2π) < 0.5
}

TEST(Sharing, AllSendsEverythingFromEveryone) {
  std::mt19937 gen(17);
  const auto scene = small_scene(gen, false, 3);
  const auto in = scene.inputs();
  lc::SharingOptions o;
  o.policy = "all";
  o.budget_ms = 1.0;  // ignored
  const auto r = lc::select_features(in, o);
  const lc::CellPartition part(in.grid_h, in.grid_w, o.cell_h, o.cell_w);
  double latency = 0;
  for (std::size_t k = 0; k < r.cavs.size(); ++k) {
    EXPECT_EQ(r.cavs[k].cells.size(), part.cells());
    const std::size_t bytes = lc::kFeatureHeaderBytes + part.cells() * lc::kCellIndexBytes +
                              static_cast<std::size_t>(in.channels) * in.grid_h * in.grid_w * 4;
    EXPECT_EQ(r.cavs[k].packet_bytes, bytes);
    latency += bytes * 8.0 / in.cavs[k].rate_bps;
  }
  EXPECT_DOUBLE_EQ(r.latency_used_s, latency);
  EXPECT_NEAR(r.utility_captured, r.utility_available, 1e-9);
}

TEST(Sharing, ZeroBudgetSendsNothing) {
  std::mt19937 gen(18);
  const auto scene = small_scene(gen, true, 2);
  const auto in = scene.inputs();
  lc::SharingOptions o;
  o.budget_ms = 0.0;
  for (const char* policy : {"greedy", "random", "where2comm"}) {
    o.policy = policy;
    const auto shared = lc::share_features(in, o);
    EXPECT_EQ(shared.selection.cells_sent, 0u);
    EXPECT_EQ(shared.selection.packet_bytes, 0u);
    EXPECT_EQ(shared.selection.request_bytes, 0u);
    EXPECT_EQ(shared.selection.latency_used_s, 0.0);
    for (const auto& rc : shared.received)
      EXPECT_TRUE(
          std::all_of(rc.features.begin(), rc.features.end(), [](float v) { return v == 0.0f; }));
  }
}

TEST(Sharing, RoundTripDeliversTheSelectedFeatures) {
  std::mt19937 gen(19);
  const auto scene = small_scene(gen, true, 4);
  const auto in = scene.inputs();
  lc::SharingOptions o;
  o.budget_ms = 0.5 * full_latency_s(in, o) * 1e3;
  const auto shared = lc::share_features(in, o);
  const std::size_t hw = static_cast<std::size_t>(in.grid_h) * in.grid_w;
  std::size_t total_cells = 0;
  for (std::size_t k = 0; k < in.cavs.size(); ++k) {
    const auto& rc = shared.received[k];
    const auto mask = lc::grid_mask(shared.selection.cavs[k].cells, shared.selection.partition);
    EXPECT_EQ(rc.agent_id, in.cavs[k].agent_id);
    EXPECT_EQ(rc.mask, mask);
    for (int c = 0; c < in.channels; ++c)
      for (std::size_t g = 0; g < hw; ++g)
        ASSERT_EQ(rc.features[c * hw + g], mask[g] ? in.cavs[k].features[c * hw + g] : 0.0f);
    total_cells += shared.selection.cavs[k].cells.size();
    EXPECT_EQ(shared.selection.cavs[k].request_bytes,
              shared.selection.cavs[k].cells.empty()
                  ? 0
                  : 40 + 4 * shared.selection.cavs[k].cells.size());
  }
  EXPECT_GT(total_cells, 0u);
  EXPECT_EQ(shared.selection.cells_sent, total_cells);
}

TEST(Sharing, RequestsCountedOnlyWhenAsked) {
  std::mt19937 gen(20);
  const auto scene = small_scene(gen, false, 3);
  const auto in = scene.inputs();
  lc::SharingOptions o;
  o.budget_ms = INFINITY;
  const auto free_req = lc::select_features(in, o);
  o.count_requests_in_budget = true;
  const auto paid_req = lc::select_features(in, o);
  EXPECT_GT(free_req.request_bytes, 0u);
  EXPECT_EQ(free_req.request_bytes, paid_req.request_bytes);
  EXPECT_DOUBLE_EQ(free_req.latency_used_s, wire_seconds(in, free_req, false));
  EXPECT_DOUBLE_EQ(paid_req.latency_used_s, wire_seconds(in, paid_req, true));
  EXPECT_GT(paid_req.latency_used_s, free_req.latency_used_s);
}

TEST(Sharing, RejectsBadInputsAndOptions) {
  std::vector<float> ego(16, 0.1f), cav(16, 0.5f), feat(2 * 16, 1.0f);
  lc::SharingInputs in;
  in.grid_h = 4;
  in.grid_w = 4;
  in.channels = 2;
  in.ego_utility = ego;
  in.cavs.push_back({1, 1e8, cav, feat});
  lc::SharingOptions o;
  EXPECT_NO_THROW((void)lc::select_features(in, o));
  auto bad = in;
  bad.cavs[0].rate_bps = 0;
  EXPECT_THROW((void)lc::select_features(bad, o), lde::DataError);
  bad = in;
  bad.cavs.push_back(in.cavs[0]);  // duplicate agent id
  EXPECT_THROW((void)lc::select_features(bad, o), lde::DataError);
  bad = in;
  bad.cavs[0].utility = std::span<const float>(cav).first(15);
  EXPECT_THROW((void)lc::select_features(bad, o), lde::DataError);
  bad = in;
  bad.cavs[0].features = std::span<const float>(feat).first(31);
  EXPECT_THROW((void)lc::select_features(bad, o), lde::DataError);
  std::vector<float> nan_map = cav;
  nan_map[3] = NAN;
  bad = in;
  bad.cavs[0].utility = nan_map;
  EXPECT_THROW((void)lc::select_features(bad, o), lde::DataError);
  bad = in;
  bad.ego_utility = nan_map;
  EXPECT_THROW((void)lc::select_features(bad, o), lde::DataError);
  bad = in;
  bad.channels = 0;
  EXPECT_THROW((void)lc::select_features(bad, o), lde::DataError);
  bad = in;
  bad.cavs[0].features = {};
  EXPECT_NO_THROW((void)lc::select_features(bad, o));  // planning alone needs no features
  EXPECT_THROW((void)lc::share_features(bad, o), lde::DataError);

  auto bo = o;
  bo.policy = "best";
  EXPECT_THROW((void)lc::select_features(in, bo), lde::ConfigError);
  EXPECT_THROW((void)lc::make_policy("best"), lde::UsageError);
  bo = o;
  bo.budget_ms = -1;
  EXPECT_THROW((void)lc::select_features(in, bo), lde::ConfigError);
  bo.budget_ms = NAN;
  EXPECT_THROW((void)lc::select_features(in, bo), lde::ConfigError);
  bo = o;
  bo.cell_h = 0;
  EXPECT_THROW((void)lc::select_features(in, bo), lde::ConfigError);
  bo = o;
  bo.where2comm_kernel = 4;
  EXPECT_THROW((void)lc::select_features(in, bo), lde::ConfigError);
  bo = o;
  bo.where2comm_sigma = 0;
  EXPECT_THROW((void)lc::select_features(in, bo), lde::ConfigError);
}

TEST(Sharing, NoCavsNoTraffic) {
  std::vector<float> ego(16, 0.1f);
  lc::SharingInputs in;
  in.grid_h = 4;
  in.grid_w = 4;
  in.channels = 2;
  in.ego_utility = ego;
  for (const auto& p : lc::policy_names()) {
    lc::SharingOptions o;
    o.policy = p;
    const auto r = lc::share_features(in, o);
    EXPECT_TRUE(r.selection.cavs.empty());
    EXPECT_EQ(r.selection.latency_used_s, 0.0);
    EXPECT_EQ(r.selection.utility_available, 0.0);
  }
}

TEST(Sharing, SyntheticScenesAreDeterministicAndSparse) {
  lc::SyntheticOptions o;
  o.grid_h = o.grid_w = 128;
  o.cavs = 3;
  const auto a = lc::make_synthetic_scene(o, 5), b = lc::make_synthetic_scene(o, 5),
             c = lc::make_synthetic_scene(o, 6);
  EXPECT_EQ(a.cav_utility, b.cav_utility);
  EXPECT_EQ(a.ego_utility, b.ego_utility);
  EXPECT_NE(a.cav_utility, c.cav_utility);
  std::size_t nonzero = 0;
  for (float v : a.cav_utility[0]) nonzero += v > 0;
  EXPECT_GT(nonzero, 0u);
  EXPECT_LT(nonzero, a.cav_utility[0].size() / 4);  // blobs, not noise
  for (const auto& l : a.links) {
    EXPECT_GE(l.distance_m, o.min_cav_distance_m);
    EXPECT_LE(l.distance_m, o.max_cav_distance_m);
    EXPECT_GT(l.rate_bps, 0.0);
  }
}

TEST(Sharing, GreedyByHandOnTwoCavs) {
  // 8×8 grid, 4×4 cells (0 1 / 2 3), C = 1 fp32: a cell costs 4 + 16·4 = 68 bytes, a header 44.
  // CAV 1 at 8 Mbit/s (1 µs per byte), CAV 2 at 4 Mbit/s (2 µs per byte); D_ego = 0.
  //   CAV 1: cell 0 at 0.5 (U = 8), cell 1 at 0.25 (U = 4)   → η = 8/68, 4/68 per µs
  //   CAV 2: cell 0 at 0.9 (U = 14.4), cell 2 at 0.6 (U = 9.6) → η = 14.4/136, 9.6/136
  // η order: (1,c0) 0.1176, (2,c0) 0.1059, (2,c2) 0.0706, (1,c1) 0.0588.
  const int H = 8, W = 8;
  std::vector<float> ego(H * W, 0.0f), a(H * W, 0.0f), b(H * W, 0.0f);
  for (int j = 0; j < 4; ++j)
    for (int k = 0; k < 4; ++k) {
      a[j * W + k] = 0.5f;
      a[j * W + 4 + k] = 0.25f;
      b[j * W + k] = 0.9f;
      b[(4 + j) * W + k] = 0.6f;
    }
  lc::SharingInputs in;
  in.grid_h = H;
  in.grid_w = W;
  in.channels = 1;
  in.ego_utility = ego;
  in.cavs.push_back({1, 8e6, a, {}});
  in.cavs.push_back({2, 4e6, b, {}});
  lc::SharingOptions o;

  // T = 300 µs: (1,c0) 112 µs ✓; (2,c0) cell taken ✗; (2,c2) 112 + 2·112 = 336 ✗;
  // (1,c1) 112 + 68 = 180 µs ✓. Greedy: CAV 1 {0, 1}, utility 12, 180 µs.
  o.budget_ms = 0.300;
  auto r = lc::select_features(in, o);
  EXPECT_EQ(r.cavs[0].cells, (std::vector<std::uint32_t>{0, 1}));
  EXPECT_TRUE(r.cavs[1].cells.empty());
  EXPECT_EQ(r.cavs[0].packet_bytes, 180u);
  EXPECT_EQ(r.cavs[0].request_bytes, 48u);  // 40 + 2·4, not counted in T by default
  EXPECT_DOUBLE_EQ(r.latency_used_s, 180e-6);
  EXPECT_NEAR(r.utility_captured, 12.0, 1e-5);
  // The optimum sends CAV 2's cell 0 alone (224 µs, 14.4): η prefers the faster link on a
  // contested cell even though the slower CAV has the larger gap there.
  EXPECT_NEAR(lc::exact_mckp(lc::build_instance(in, o)).value, 14.4, 1e-5);

  // T = 360 µs: (1,c0) 112 ✓; (2,c2) 112 + 224 = 336 ✓; (1,c1) 180 + 224 = 404 ✗. Greedy 17.6.
  // The optimum, CAV 2 {0, 2} = 2 µs · (44 + 136) = 360 µs, meets the budget exactly: 24.
  o.budget_ms = 0.360;
  r = lc::select_features(in, o);
  EXPECT_EQ(r.cavs[0].cells, (std::vector<std::uint32_t>{0}));
  EXPECT_EQ(r.cavs[1].cells, (std::vector<std::uint32_t>{2}));
  EXPECT_NEAR(r.utility_captured, 17.6, 1e-5);
  const auto ex = lc::exact_mckp(lc::build_instance(in, o));
  EXPECT_NEAR(ex.value, 24.0, 1e-5);
  EXPECT_DOUBLE_EQ(ex.seconds, 360e-6);

  // With the requests charged too (40-byte header + 4 per cell at the same rate), T = 360 µs
  // no longer fits (1,c0) + (2,c2): 1·(84 + 72) + 2·(84 + 72) = 468 µs; greedy takes (1,c0) and
  // (1,c1): 84 + 144 = 228 µs.
  o.count_requests_in_budget = true;
  r = lc::select_features(in, o);
  EXPECT_EQ(r.cavs[0].cells, (std::vector<std::uint32_t>{0, 1}));
  EXPECT_TRUE(r.cavs[1].cells.empty());
  EXPECT_DOUBLE_EQ(r.latency_used_s, 228e-6);

  // full: each positive cell from its largest gap: c0 from CAV 2, c1 from CAV 1, c2 from CAV 2.
  o.policy = "full";
  r = lc::select_features(in, o);
  EXPECT_EQ(r.cavs[0].cells, (std::vector<std::uint32_t>{1}));
  EXPECT_EQ(r.cavs[1].cells, (std::vector<std::uint32_t>{0, 2}));
  EXPECT_NEAR(r.utility_captured, 28.0, 1e-5);
}

TEST(Sharing, SyntheticBackgroundMakesGapsDense) {
  lc::SyntheticOptions o;
  o.grid_h = o.grid_w = 64;
  o.res_m = 1.6;
  o.cavs = 2;
  const auto sparse = lc::make_synthetic_scene(o, 3);
  o.background = 0.05;
  const auto dense = lc::make_synthetic_scene(o, 3);
  auto positive_gaps = [](const lc::SyntheticScene& s) {
    std::size_t n = 0;
    for (std::size_t g = 0; g < s.ego_utility.size(); ++g)
      n += s.cav_utility[0][g] > s.ego_utility[g];
    return n;
  };
  EXPECT_LT(positive_gaps(sparse), 64u * 64u / 4);
  EXPECT_GT(positive_gaps(dense), 64u * 64u / 4);  // about half the grids in range
  for (float v : dense.cav_utility[1]) ASSERT_LE(v, 1.0f);
}
