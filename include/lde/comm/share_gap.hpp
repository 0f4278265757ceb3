#pragma once
// The optimality gap of the sharing planner (`lde share-gap`, docs/sharing.md): on random instances
// with the structure of real utility maps (synthetic.hpp), the utility the greedy plan captures
// against the exact MCKP optimum (where branch and bound finishes) and the LP upper bound, beside
// the random and where2comm policies. Torch-free.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "lde/comm/sharing.hpp"
#include "lde/comm/synthetic.hpp"
#include "lde/core/progress.hpp"

namespace lde::comm {

struct ShareGapOptions {
  int instances = 100;
  /// The scenes: grid, resolution, CAVs, channels, background; instance i uses seed + i.
  SyntheticOptions scene;
  /// Cell size and wire dtype of the plans (policy and budget are set per instance).
  SharingOptions sharing;
  /// The budget T in ms; unset: budget_fraction × the latency `full` needs on each instance.
  std::optional<double> budget_ms;
  double budget_fraction = 0.3;
  std::uint64_t seed = 0;
  enum class Exact { automatic, on, off } exact = Exact::automatic;  // automatic: instances ≤ 400 items
  std::uint64_t node_limit = 20'000'000;  // branch-and-bound nodes per exact solve

  /// UsageError naming the option (as `lde share-gap` spells it) for a value that makes no sense.
  void validate() const;
};

/// n, mean and min of a ratio over the instances where it is defined.
struct GapStat {
  std::vector<double> values;
  void add(double v) { values.push_back(v); }
  double mean() const;
  double min() const;
};

struct ShareGapInstance {
  std::uint64_t seed = 0;
  std::size_t items = 0;
  double budget_ms = 0, full_latency_ms = 0;
  double greedy = 0, random = 0, random_positive_only = 0, where2comm = 0;
  std::optional<double> exact;
  double lp_bound = 0, available = 0;
  double greedy_latency_ms = 0;
  std::size_t greedy_cells = 0;
};

struct ShareGapResult {
  GapStat greedy_over_exact, exact_over_lp, greedy_over_lp, random_over_lp, random_positive_only_over_lp,
      where2comm_over_lp, greedy_ms, budget_used, budget_ms;
  int greedy_optimal = 0, exact_solved = 0, exact_skipped = 0, no_utility = 0, greedy_below_random_positive_only = 0;
  std::vector<ShareGapInstance> instances;
};

/// Runs the instances (`progress`, when given, advances once per instance).
ShareGapResult share_gap(const ShareGapOptions& options, Progress* progress = nullptr);

/// The summary and the per-instance values (the `lde share-gap --json` document).
nlohmann::json to_json(const ShareGapOptions& options, const ShareGapResult& result);

/// The terminal summary.
std::string format_share_gap(const ShareGapOptions& options, const ShareGapResult& result);

}  // namespace lde::comm
