#pragma once
// The feature-selection problem (5) as a multiple-choice knapsack with per-owner fixed costs:
// groups are cells (constraint 5b: at most one item per group), owners are CAVs, an item is
// "cell g from CAV k" with value = its cell utility gap and a size in bytes; the one knapsack is
// the latency budget (5c): Σ_k bytes_k · 8 / R_k ≤ T, where bytes_k includes the packet header of
// owner k once it sends anything (a fixed charge).
//
// greedy_mckp is the paper's heuristic (docs/sharing.md#policies); exact_mckp (branch and bound)
// and lp_upper_bound measure how far it is from optimal.

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace lde::comm {

struct MckpItem {
  std::uint32_t group = 0;  // cell index
  std::uint32_t owner = 0;  // CAV index into owner_rate_bps
  double value = 0.0;       // utility (≥ 0; the planner's greedy items are > 0)
  std::uint64_t bytes = 0;  // bytes this item adds to its owner's packet (> 0)
};

struct MckpInstance {
  std::uint32_t groups = 0;
  std::vector<double> owner_rate_bps;            // R_k (> 0)
  std::vector<std::uint64_t> owner_fixed_bytes;  // charged once when owner k sends anything
  std::vector<MckpItem> items;
  double budget_s = 0.0;  // T; +inf allowed

  /// Seconds to send `bytes` from owner k: bytes · 8 / R_k.
  double seconds(std::uint32_t owner, std::uint64_t bytes) const {
    return static_cast<double>(bytes) * 8.0 / owner_rate_bps[owner];
  }
};

/// The one budget test of the planner, the solvers and the tests: seconds ≤ T up to 4 ulp
/// (≈ 9e-16 relative, under a femtosecond of a 300 ms budget). The slack absorbs the rounding of
/// a decimal T (0.36 ms / 1000 is a hair below 360 µs = 1440 bytes · 8 / 4 Mbit/s as doubles), so
/// a budget met exactly on paper is met in code. What it can admit beyond T is < 9e-16·T (0.3 fs
/// at 300 ms), far below the ≥ 7 ns one byte takes at any rate eq. (3) gives (≤ 1.2 Gbit/s).
[[nodiscard]] inline bool within_budget(double seconds, double budget_s) {
  return seconds <= budget_s + budget_s * (4 * 2.220446049250313e-16);
}

/// Throws lde::Error for an inconsistent instance (index out of range, value < 0 or non-finite,
/// bytes 0, rate ≤ 0, NaN budget, negative budget).
void validate(const MckpInstance& instance);

struct MckpSolution {
  std::vector<std::size_t> chosen;         // indices into items, in the order taken
  std::vector<std::uint64_t> owner_bytes;  // per owner, fixed charge included when it sends
  double value = 0.0;
  double seconds = 0.0;  // Σ_k seconds(k, owner_bytes[k]), summed in owner order
};

/// Latency of per-owner byte totals, summed in owner order (the one formula the budget check and
/// every report use, so "≤ T" means the same thing everywhere).
[[nodiscard]] double total_seconds(const MckpInstance& instance,
                                   std::span<const std::uint64_t> owner_bytes);

/// Takes `order` (item indices) one by one, keeping an item when its group is still free
/// (if `exclusive_groups`) and the total latency with it — its owner's fixed charge included when
/// that owner has nothing yet — stays ≤ budget_s; skips it otherwise and goes on to the end.
[[nodiscard]] MckpSolution take_in_order(const MckpInstance& instance,
                                         std::span<const std::size_t> order, bool exclusive_groups);

/// The paper's rule (docs/sharing.md#policies): items sorted by η = value / Δt
/// (Δt = bytes·8/R_owner, fixed charge not included) descending, ties by group then owner
/// ascending, then take_in_order(exclusive).
[[nodiscard]] MckpSolution greedy_mckp(const MckpInstance& instance);

struct ExactOptions {
  std::uint64_t node_limit = 50'000'000;  // branch-and-bound nodes before giving up (ours)
};

/// The optimum of the instance (fixed charges included) by depth-first branch and bound over the
/// groups, pruned with the LP bound of the remaining groups. Throws lde::Error when node_limit is
/// exceeded (the instance is too large for an exact answer).
[[nodiscard]] MckpSolution exact_mckp(const MckpInstance& instance,
                                      const ExactOptions& options = {});

/// Upper bound on the optimum: the LP relaxation of the MCKP (0 ≤ x ≤ 1, Σ_group x ≤ 1, one
/// knapsack) with the fixed charges dropped except the smallest one, which any non-empty solution
/// pays (budget T − min_k fixed_k). Solved exactly by the classic argument (Sinha & Zoltners 1979;
/// Kellerer et al. 2004, §11.2): per group keep the upper convex hull of (Δt, value) from (0, 0),
/// sort all hull increments by slope and fill the budget, the last one fractionally.
[[nodiscard]] double lp_upper_bound(const MckpInstance& instance);

/// The LP value for a given knapsack capacity `capacity_s`, fixed charges ignored (exposed for
/// tests; lp_upper_bound calls it with T − min fixed charge).
[[nodiscard]] double mckp_lp_value(const MckpInstance& instance, double capacity_s);

}  // namespace lde::comm
