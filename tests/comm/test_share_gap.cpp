// comm::share_gap (`lde share-gap`): on small instances the exact optimum is reached, greedy never
// beats it nor the LP bound, results depend on the seed only, and bad options are named.
#include <gtest/gtest.h>

#include "lde/comm/share_gap.hpp"
#include "lde/core/error.hpp"

namespace {

lde::comm::ShareGapOptions small() {
  lde::comm::ShareGapOptions o;
  o.instances = 6;
  o.scene.grid_h = o.scene.grid_w = 32;
  o.scene.res_m = 3.2;
  o.scene.cavs = 3;
  o.sharing.cell_h = o.sharing.cell_w = 8;
  o.seed = 4;
  return o;
}

TEST(ShareGap, GreedyIsBoundedByTheExactOptimumAndTheLpBound) {
  const auto o = small();
  const auto r = lde::comm::share_gap(o);
  ASSERT_EQ(r.instances.size(), 6u);
  EXPECT_EQ(r.exact_solved + r.exact_skipped, 6);
  EXPECT_GT(r.exact_solved, 0);
  for (const auto& s : r.instances) {
    EXPECT_LE(s.greedy, s.lp_bound * (1 + 1e-9) + 1e-12);
    if (s.exact) {
      EXPECT_LE(s.greedy, *s.exact * (1 + 1e-9) + 1e-12);
      EXPECT_LE(*s.exact, s.lp_bound * (1 + 1e-9) + 1e-12);
    }
    EXPECT_LE(s.greedy_latency_ms, s.budget_ms * (1 + 1e-9));
    EXPECT_NEAR(s.budget_ms, 0.3 * s.full_latency_ms, 1e-9 * s.full_latency_ms);
  }
  for (double v : r.greedy_over_exact.values) EXPECT_LE(v, 1 + 1e-9);
  const auto j = lde::comm::to_json(o, r);
  EXPECT_EQ(j["per_instance"].size(), 6u);
  EXPECT_EQ(j["greedy_over_lp"]["n"], r.greedy_over_lp.values.size());
  EXPECT_EQ(j["grid"], nlohmann::json::array({32, 32}));
  EXPECT_NE(lde::comm::format_share_gap(o, r).find("greedy / exact"), std::string::npos);
}

TEST(ShareGap, TheSeedAloneDecides) {
  const auto a = lde::comm::share_gap(small());
  const auto b = lde::comm::share_gap(small());
  ASSERT_EQ(a.instances.size(), b.instances.size());
  for (std::size_t i = 0; i < a.instances.size(); ++i) {
    EXPECT_EQ(a.instances[i].greedy, b.instances[i].greedy);
    EXPECT_EQ(a.instances[i].exact, b.instances[i].exact);
  }
  auto other = small();
  other.seed = 5;
  // Instance i uses seed + i: seed 5's first instance is seed 4's second.
  EXPECT_EQ(lde::comm::share_gap(other).instances[0].greedy, a.instances[1].greedy);
}

TEST(ShareGap, BadOptionsAreNamed) {
  auto o = small();
  o.instances = 0;
  EXPECT_THROW(o.validate(), lde::UsageError);
  o = small();
  o.scene.background = 1;
  try {
    o.validate();
    ADD_FAILURE();
  } catch (const lde::UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("--background"), std::string::npos);
  }
  o = small();
  o.budget_ms = -1;
  EXPECT_THROW((void)lde::comm::share_gap(o), lde::UsageError);
}

}  // namespace
