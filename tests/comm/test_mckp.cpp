#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "lde/comm/mckp.hpp"
#include "lde/core/error.hpp"

namespace lc = lde::comm;

namespace {

struct Gen {
  int owners = 3;
  std::uint32_t groups = 6;
  double density = 0.7;  // probability that an owner has an item for a group
  bool equal_costs = false;
  bool fixed = true;
};

lc::MckpInstance random_instance(const Gen& g, std::mt19937& gen) {
  lc::MckpInstance inst;
  inst.groups = g.groups;
  std::uniform_real_distribution<double> rate(2e8, 1e9), val(0.01, 5.0);
  std::uniform_int_distribution<int> bytes(500, 5000), fixed(20, 600);
  std::bernoulli_distribution has(g.density);
  for (int k = 0; k < g.owners; ++k) {
    inst.owner_rate_bps.push_back(g.equal_costs ? 5e8 : rate(gen));
    inst.owner_fixed_bytes.push_back(g.fixed ? fixed(gen) : 0);
  }
  double all_s = 0;
  for (std::uint32_t grp = 0; grp < g.groups; ++grp)
    for (int k = 0; k < g.owners; ++k)
      if (has(gen)) {
        const std::uint64_t b = g.equal_costs ? 4100 : bytes(gen);
        inst.items.push_back({grp, static_cast<std::uint32_t>(k), val(gen), b});
        all_s += inst.seconds(k, b);
      }
  std::uniform_real_distribution<double> frac(0.05, 0.8);
  inst.budget_s = frac(gen) * all_s / std::max(1, g.owners / 2);
  return inst;
}

// Every assignment of at most one item per group: the reference optimum for tiny instances.
double brute_force(const lc::MckpInstance& inst) {
  std::vector<std::vector<std::size_t>> by_group(inst.groups);
  for (std::size_t i = 0; i < inst.items.size(); ++i) by_group[inst.items[i].group].push_back(i);
  double best = 0.0;
  std::vector<std::uint64_t> bytes(inst.owner_rate_bps.size(), 0);
  auto rec = [&](auto&& self, std::uint32_t g, double value) -> void {
    if (g == inst.groups) {
      if (lc::within_budget(lc::total_seconds(inst, bytes), inst.budget_s))
        best = std::max(best, value);
      return;
    }
    self(self, g + 1, value);
    for (std::size_t i : by_group[g]) {
      const auto& it = inst.items[i];
      const auto old = bytes[it.owner];
      bytes[it.owner] += it.bytes + (old == 0 ? inst.owner_fixed_bytes[it.owner] : 0);
      self(self, g + 1, value + it.value);
      bytes[it.owner] = old;
    }
  };
  rec(rec, 0, 0.0);
  return best;
}

// The LP optimum by duality, independent of the hull construction: the dual of the MCKP LP is
// min_{λ ≥ 0} λ·T + Σ_g max(0, max_i v_i − λ c_i), a convex piecewise-linear function whose
// minimum lies at λ = 0 or a breakpoint (v_i/c_i or (v_i − v_j)/(c_i − c_j) within a group).
double lp_by_duality(const lc::MckpInstance& inst, double capacity) {
  std::vector<std::vector<std::pair<double, double>>> g(inst.groups);
  for (const auto& it : inst.items)
    g[it.group].emplace_back(inst.seconds(it.owner, it.bytes), it.value);
  std::vector<double> lambdas{0.0};
  for (const auto& items : g)
    for (std::size_t a = 0; a < items.size(); ++a) {
      lambdas.push_back(items[a].second / items[a].first);
      for (std::size_t b = 0; b < a; ++b)
        if (items[a].first != items[b].first)
          lambdas.push_back((items[a].second - items[b].second) /
                            (items[a].first - items[b].first));
    }
  double best = INFINITY;
  for (double l : lambdas) {
    if (l < 0) continue;
    double d = l * capacity;
    for (const auto& items : g) {
      double m = 0.0;
      for (const auto& [c, v] : items) m = std::max(m, v - l * c);
      d += m;
    }
    best = std::min(best, d);
  }
  return best;
}

bool feasible(const lc::MckpInstance& inst, const lc::MckpSolution& s) {
  std::vector<char> used(inst.groups, 0);
  std::vector<std::uint64_t> bytes(inst.owner_rate_bps.size(), 0);
  for (std::size_t i : s.chosen) {
    const auto& it = inst.items[i];
    if (used[it.group]++) return false;
    bytes[it.owner] += it.bytes + (bytes[it.owner] == 0 ? inst.owner_fixed_bytes[it.owner] : 0);
  }
  return bytes == s.owner_bytes && lc::within_budget(lc::total_seconds(inst, bytes), inst.budget_s);
}

}  // namespace

TEST(Mckp, ExactMatchesBruteForce) {
  std::mt19937 gen(1);
  for (int it = 0; it < 300; ++it) {
    Gen g;
    g.owners = 1 + it % 3;
    g.groups = 2 + it % 6;
    g.fixed = it % 4 != 0;
    const auto inst = random_instance(g, gen);
    const auto ex = lc::exact_mckp(inst);
    ASSERT_TRUE(feasible(inst, ex)) << it;
    EXPECT_NEAR(ex.value, brute_force(inst), 1e-9) << it;
  }
}

TEST(Mckp, GreedyIsFeasibleAndBoundedByExactAndLp) {
  std::mt19937 gen(2);
  int strictly_below = 0;
  for (int it = 0; it < 300; ++it) {
    Gen g;
    g.owners = 2 + it % 3;
    g.groups = 4 + it % 7;
    const auto inst = random_instance(g, gen);
    const auto gr = lc::greedy_mckp(inst);
    const auto ex = lc::exact_mckp(inst);
    const double lp = lc::lp_upper_bound(inst);
    ASSERT_TRUE(feasible(inst, gr)) << it;
    EXPECT_LE(gr.value, ex.value + 1e-9) << it;
    EXPECT_LE(ex.value, lp * (1 + 1e-9) + 1e-12) << it;
    strictly_below += gr.value < ex.value - 1e-9;
  }
  // The instances are hard enough that greedy is not always optimal (else the test says nothing).
  EXPECT_GT(strictly_below, 0);
}

TEST(Mckp, GreedyIsOptimalWhenAllItemsCostTheSame) {
  // Equal rates, equal sizes, no fixed charge: the budget allows a number of items, and taking
  // the largest values, one per group, in order is optimal (a matroid: exchange argument).
  std::mt19937 gen(3);
  for (int it = 0; it < 300; ++it) {
    Gen g;
    g.owners = 1 + it % 5;
    g.groups = 3 + it % 8;
    g.equal_costs = true;
    g.fixed = false;
    const auto inst = random_instance(g, gen);
    const auto gr = lc::greedy_mckp(inst);
    ASSERT_TRUE(feasible(inst, gr));
    EXPECT_NEAR(gr.value, lc::exact_mckp(inst).value, 1e-9) << it;
  }
}

TEST(Mckp, LpValueEqualsItsDual) {
  std::mt19937 gen(4);
  for (int it = 0; it < 300; ++it) {
    Gen g;
    g.owners = 1 + it % 4;
    g.groups = 1 + it % 9;
    const auto inst = random_instance(g, gen);
    for (double cap : {0.0, inst.budget_s * 0.3, inst.budget_s, inst.budget_s * 10}) {
      const double primal = lc::mckp_lp_value(inst, cap);
      const double dual = lp_by_duality(inst, cap);
      EXPECT_NEAR(primal, dual, 1e-9 * std::max(1.0, dual)) << it << " cap " << cap;
    }
  }
}

TEST(Mckp, GreedyCanLoseToAnotherOrder) {
  // Why "greedy ≥ random" cannot be asserted per instance: a small efficient item blocks a
  // large one. A: 1 000 bytes, value 2 (η = 2/8µs); B: 10 000 bytes, value 10 (η = 10/80µs).
  lc::MckpInstance inst;
  inst.groups = 2;
  inst.owner_rate_bps = {1e9};
  inst.owner_fixed_bytes = {0};
  inst.items = {{0, 0, 2.0, 1000}, {1, 0, 10.0, 10000}};
  inst.budget_s = inst.seconds(0, 10000);  // room for B alone, exactly
  const auto gr = lc::greedy_mckp(inst);
  EXPECT_DOUBLE_EQ(gr.value, 2.0);
  const std::vector<std::size_t> b_first{1, 0};
  EXPECT_DOUBLE_EQ(lc::take_in_order(inst, b_first, true).value, 10.0);  // budget exactly met
  EXPECT_DOUBLE_EQ(lc::exact_mckp(inst).value, 10.0);
  EXPECT_GE(lc::lp_upper_bound(inst), 10.0);
}

TEST(Mckp, FixedChargeIsPaidOncePerOwner) {
  lc::MckpInstance inst;
  inst.groups = 3;
  inst.owner_rate_bps = {8e6, 8e6};  // 1 byte per µs
  inst.owner_fixed_bytes = {100, 100};
  inst.items = {{0, 0, 3.0, 1000}, {1, 0, 2.0, 1000}, {2, 1, 2.5, 1000}};
  inst.budget_s = 2100e-6;  // one header + two items, not two headers + two items
  const auto gr = lc::greedy_mckp(inst);
  // η order: item 0 (3), item 2 (2.5), item 1 (2). Item 2 needs a second header: 2200 µs > T.
  ASSERT_EQ(gr.chosen.size(), 2u);
  EXPECT_EQ(gr.chosen[0], 0u);
  EXPECT_EQ(gr.chosen[1], 1u);
  EXPECT_EQ(gr.owner_bytes, (std::vector<std::uint64_t>{2100, 0}));
  EXPECT_DOUBLE_EQ(gr.seconds, 2100e-6);
  EXPECT_DOUBLE_EQ(lc::exact_mckp(inst).value, 5.0);
  inst.budget_s = 2199e-6;
  EXPECT_DOUBLE_EQ(lc::greedy_mckp(inst).value, 5.0);
  inst.budget_s = 2200e-6;
  EXPECT_DOUBLE_EQ(lc::greedy_mckp(inst).value, 5.5);
  // The bound pays the smallest header once: T − 100 µs of items.
  EXPECT_NEAR(lc::lp_upper_bound(inst), lc::mckp_lp_value(inst, 2100e-6), 1e-12);
}

TEST(Mckp, EdgeCases) {
  lc::MckpInstance inst;
  inst.groups = 2;
  inst.owner_rate_bps = {1e8};
  inst.owner_fixed_bytes = {44};
  EXPECT_EQ(lc::greedy_mckp(inst).value, 0.0);  // no items
  EXPECT_EQ(lc::lp_upper_bound(inst), 0.0);
  inst.items = {{0, 0, 1.0, 100}, {1, 0, 1.5, 100}};
  inst.budget_s = 0.0;
  EXPECT_TRUE(lc::greedy_mckp(inst).chosen.empty());
  EXPECT_EQ(lc::exact_mckp(inst).value, 0.0);
  EXPECT_EQ(lc::lp_upper_bound(inst), 0.0);
  inst.budget_s = INFINITY;
  EXPECT_DOUBLE_EQ(lc::greedy_mckp(inst).value, 2.5);
  EXPECT_DOUBLE_EQ(lc::lp_upper_bound(inst), 2.5);
  EXPECT_DOUBLE_EQ(lc::exact_mckp(inst).value, 2.5);
  inst.items.push_back({2, 0, 1.0, 10});  // group out of range
  EXPECT_THROW(lc::validate(inst), lde::Error);
  inst.items.back() = {1, 0, NAN, 10};
  EXPECT_THROW(lc::validate(inst), lde::Error);
  inst.items.back() = {1, 0, 1.0, 0};
  EXPECT_THROW(lc::validate(inst), lde::Error);
}

TEST(Mckp, ExactGivesUpPastTheNodeLimit) {
  std::mt19937 gen(6);
  Gen g;
  g.owners = 4;
  g.groups = 40;
  g.density = 1.0;
  const auto inst = random_instance(g, gen);
  lc::ExactOptions o;
  o.node_limit = 100;
  EXPECT_THROW((void)lc::exact_mckp(inst, o), lde::Error);
}

TEST(Mckp, GreedyOrderMatchesAComparisonSortReference) {
  // greedy_mckp sorts by radix on the bits of η; the reference sorts with std::sort and the
  // The rule of docs/sharing.md#policies spelled out: η descending, then cell, then CAV.
  std::mt19937 gen(8);
  for (int it = 0; it < 200; ++it) {
    Gen g;
    g.owners = 1 + it % 5;
    g.groups = 5 + it % 30;
    g.equal_costs = it % 3 == 0;  // many exact ties in η
    auto inst = random_instance(g, gen);
    if (it % 2) std::shuffle(inst.items.begin(), inst.items.end(), gen);  // any input order
    if (it % 5 == 0)
      for (auto& item : inst.items) item.value = std::round(item.value);  // more ties
    std::vector<std::size_t> order(inst.items.size());
    for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      const auto &ia = inst.items[a], &ib = inst.items[b];
      const double ea = ia.value / inst.seconds(ia.owner, ia.bytes);
      const double eb = ib.value / inst.seconds(ib.owner, ib.bytes);
      if (ea != eb) return ea > eb;
      if (ia.group != ib.group) return ia.group < ib.group;
      return ia.owner < ib.owner;
    });
    const auto ref = lc::take_in_order(inst, order, /*exclusive_groups=*/true);
    const auto gr = lc::greedy_mckp(inst);
    EXPECT_EQ(gr.chosen, ref.chosen) << it;
    EXPECT_EQ(gr.owner_bytes, ref.owner_bytes) << it;
  }
}

TEST(Mckp, GreedyTiesGoToTheLowerCellThenTheLowerCav) {
  lc::MckpInstance inst;
  inst.groups = 3;
  inst.owner_rate_bps = {1e8, 1e8};
  inst.owner_fixed_bytes = {0, 0};
  // All η equal; listed in reverse order.
  inst.items = {{2, 1, 1.0, 100}, {2, 0, 1.0, 100}, {1, 1, 1.0, 100}, {1, 0, 1.0, 100}};
  inst.budget_s = inst.seconds(0, 200);  // two items
  const auto gr = lc::greedy_mckp(inst);
  EXPECT_EQ(gr.chosen, (std::vector<std::size_t>{3, 1}));  // (cell 1, CAV 0), then (cell 2, CAV 0)
}
