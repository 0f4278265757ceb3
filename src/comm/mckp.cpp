#include "lde/comm/mckp.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <numeric>

#include "lde/core/error.hpp"

namespace lde::comm {

namespace {

struct Increment {
  std::uint32_t group;
  double cost;  // seconds
  double value;
  double slope;  // value / cost
};

// Upper convex hull increments of every group (Kellerer et al. §11.2). Items are (cost, value)
// with cost = seconds of the item alone; dominated and LP-dominated items drop out.
std::vector<Increment> hull_increments(const MckpInstance& inst) {
  std::vector<std::vector<std::pair<double, double>>> per_group(inst.groups);
  for (const auto& it : inst.items)
    per_group[it.group].emplace_back(inst.seconds(it.owner, it.bytes), it.value);
  std::vector<Increment> incs;
  std::vector<std::pair<double, double>> hull;
  for (std::uint32_t g = 0; g < inst.groups; ++g) {
    auto& pts = per_group[g];
    if (pts.empty()) continue;
    std::sort(pts.begin(), pts.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first < b.first : a.second > b.second;
    });
    hull.assign(1, {0.0, 0.0});
    for (const auto& p : pts) {
      if (p.second <= hull.back().second) continue;  // costs more, gives no more
      while (hull.size() >= 2) {
        const auto& a = hull[hull.size() - 2];
        const auto& b = hull.back();
        // b is LP-dominated when the slope a→b does not exceed b→p.
        if ((b.second - a.second) * (p.first - b.first) <=
            (p.second - b.second) * (b.first - a.first))
          hull.pop_back();
        else
          break;
      }
      hull.push_back(p);
    }
    for (std::size_t k = 1; k < hull.size(); ++k) {
      const double dc = hull[k].first - hull[k - 1].first;
      const double dv = hull[k].second - hull[k - 1].second;
      incs.push_back({g, dc, dv, dv / dc});
    }
  }
  std::stable_sort(incs.begin(), incs.end(),
                   [](const Increment& a, const Increment& b) { return a.slope > b.slope; });
  return incs;
}

// Fills `capacity` with the increments (sorted by slope) whose group passes `use`.
template <typename Use>
double fill(const std::vector<Increment>& incs, double capacity, Use use) {
  double value = 0.0;
  for (const auto& inc : incs) {
    if (!use(inc.group)) continue;
    if (inc.cost <= capacity) {
      value += inc.value;
      capacity -= inc.cost;
    } else {
      value += inc.value * (capacity / inc.cost);
      break;
    }
  }
  return value;
}

}  // namespace

void validate(const MckpInstance& inst) {
  const std::size_t owners = inst.owner_rate_bps.size();
  if (inst.owner_fixed_bytes.size() != owners)
    throw Error(fmt::format("MCKP instance: {} rates but {} fixed charges", owners,
                            inst.owner_fixed_bytes.size()));
  for (std::size_t k = 0; k < owners; ++k)
    if (!(std::isfinite(inst.owner_rate_bps[k]) && inst.owner_rate_bps[k] > 0))
      throw Error(fmt::format("MCKP instance: owner {} rate {} must be finite and > 0", k,
                              inst.owner_rate_bps[k]));
  if (std::isnan(inst.budget_s) || inst.budget_s < 0)
    throw Error(fmt::format("MCKP instance: budget {} s must be >= 0", inst.budget_s));
  for (std::size_t i = 0; i < inst.items.size(); ++i) {
    const auto& it = inst.items[i];
    if (it.group >= inst.groups || it.owner >= owners ||
        !(std::isfinite(it.value) && it.value >= 0) || it.bytes == 0)
      throw Error(
          fmt::format("MCKP instance: item {} (group {}, owner {}, value {}, {} bytes) is "
                      "invalid (value must be finite and >= 0, bytes > 0)",
                      i, it.group, it.owner, it.value, it.bytes));
  }
}

double total_seconds(const MckpInstance& inst, std::span<const std::uint64_t> owner_bytes) {
  double s = 0.0;
  for (std::size_t k = 0; k < owner_bytes.size(); ++k)
    if (owner_bytes[k] > 0) s += inst.seconds(static_cast<std::uint32_t>(k), owner_bytes[k]);
  return s;
}

MckpSolution take_in_order(const MckpInstance& inst, std::span<const std::size_t> order,
                           bool exclusive_groups) {
  const std::size_t owners = inst.owner_rate_bps.size();
  MckpSolution sol;
  sol.owner_bytes.assign(owners, 0);
  std::vector<double> owner_s(owners, 0.0);
  std::vector<char> taken(exclusive_groups ? inst.groups : 0, 0);
  for (std::size_t idx : order) {
    const MckpItem& it = inst.items[idx];
    if (exclusive_groups && taken[it.group]) continue;  // (5b)
    const std::uint64_t nb =
        sol.owner_bytes[it.owner] + it.bytes +
        (sol.owner_bytes[it.owner] == 0 ? inst.owner_fixed_bytes[it.owner] : 0);
    const double ns = inst.seconds(it.owner, nb);
    // Same owner-order sum as total_seconds, with this owner's new total: (5c).
    double total = 0.0;
    for (std::size_t k = 0; k < owners; ++k) total += (k == it.owner) ? ns : owner_s[k];
    if (!within_budget(total, inst.budget_s)) continue;  // (5c)
    sol.owner_bytes[it.owner] = nb;
    owner_s[it.owner] = ns;
    sol.value += it.value;
    sol.chosen.push_back(idx);
    if (exclusive_groups) taken[it.group] = 1;
  }
  sol.seconds = total_seconds(inst, sol.owner_bytes);
  return sol;
}

MckpSolution greedy_mckp(const MckpInstance& inst) {
  if (inst.items.size() > std::numeric_limits<std::uint32_t>::max())
    throw Error("greedy MCKP: more than 2^32 items");
  // Sorting dominates the planner on dense maps (5 × 4096 candidates), so: stable LSD radix sort
  // on the bits of η (positive doubles order like their bit patterns), 8 bits per pass, passes
  // where every key has the same byte skipped; ties keep the input order, which is made
  // (group, owner) ascending first — the tie rule of docs/sharing.md#policies.
  const std::size_t n = inst.items.size();
  struct Key {
    std::uint64_t rank;  // ascending rank = descending η
    std::uint32_t idx;
  };
  // Per-thread scratch, reused across calls: fresh ~0.7 MB per call on dense maps cost more in
  // page faults (glibc returns it to the OS) than the planning itself.
  struct Scratch {
    std::vector<std::uint32_t> idx;
    std::vector<Key> keys, tmp;
    std::vector<std::size_t> order;
  };
  thread_local Scratch scratch;
  auto& idx = scratch.idx;
  auto& keys = scratch.keys;
  auto& tmp = scratch.tmp;
  auto& order = scratch.order;
  idx.resize(n);
  keys.resize(n);
  tmp.resize(n);
  order.resize(n);
  for (std::size_t i = 0; i < n; ++i) idx[i] = static_cast<std::uint32_t>(i);
  const auto by_group_owner = [&](std::uint32_t a, std::uint32_t b) {
    const auto &ia = inst.items[a], &ib = inst.items[b];
    return ia.group != ib.group ? ia.group < ib.group : ia.owner < ib.owner;
  };
  if (!std::is_sorted(idx.begin(), idx.end(), by_group_owner))
    std::stable_sort(idx.begin(), idx.end(), by_group_owner);
  for (std::size_t k = 0; k < n; ++k) {
    const auto& it = inst.items[idx[k]];
    const double eta = it.value / inst.seconds(it.owner, it.bytes);  // η ≥ 0
    keys[k] = {~std::bit_cast<std::uint64_t>(eta), idx[k]};
  }
  for (int shift = 0; shift < 64; shift += 8) {
    std::size_t count[257] = {};
    for (const Key& key : keys) ++count[((key.rank >> shift) & 0xff) + 1];
    if (std::any_of(std::begin(count) + 1, std::end(count), [&](std::size_t c) { return c == n; }))
      continue;  // every key has this byte: the pass would not move anything
    for (int b = 0; b < 256; ++b) count[b + 1] += count[b];
    for (const Key& key : keys) tmp[count[(key.rank >> shift) & 0xff]++] = key;
    keys.swap(tmp);
  }
  for (std::size_t k = 0; k < n; ++k) order[k] = keys[k].idx;
  return take_in_order(inst, order, /*exclusive_groups=*/true);
}

double mckp_lp_value(const MckpInstance& inst, double capacity_s) {
  if (!(capacity_s >= 0)) return 0.0;
  const auto incs = hull_increments(inst);
  return fill(incs, capacity_s, [](std::uint32_t) { return true; });
}

double lp_upper_bound(const MckpInstance& inst) {
  if (inst.items.empty()) return 0.0;
  double min_fixed = std::numeric_limits<double>::infinity();
  for (const auto& it : inst.items)
    min_fixed = std::min(min_fixed, inst.seconds(it.owner, inst.owner_fixed_bytes[it.owner]));
  const double capacity = inst.budget_s - min_fixed;
  if (capacity < 0) return 0.0;  // not even one header fits: only the empty selection is feasible
  return mckp_lp_value(inst, capacity);
}

MckpSolution exact_mckp(const MckpInstance& inst, const ExactOptions& options) {
  validate(inst);
  const std::size_t owners = inst.owner_rate_bps.size();
  // Active groups (those with items), by their best value descending: good solutions early.
  std::vector<std::vector<std::size_t>> group_items(inst.groups);
  for (std::size_t i = 0; i < inst.items.size(); ++i) group_items[inst.items[i].group].push_back(i);
  std::vector<std::uint32_t> active;
  std::vector<double> best_in(inst.groups, 0.0);
  for (std::uint32_t g = 0; g < inst.groups; ++g) {
    auto& v = group_items[g];
    if (v.empty()) continue;
    std::sort(v.begin(), v.end(), [&](std::size_t a, std::size_t b) {
      return inst.items[a].value != inst.items[b].value ? inst.items[a].value > inst.items[b].value
                                                        : a < b;
    });
    best_in[g] = inst.items[v.front()].value;
    active.push_back(g);
  }
  std::stable_sort(active.begin(), active.end(),
                   [&](std::uint32_t a, std::uint32_t b) { return best_in[a] > best_in[b]; });
  std::vector<std::size_t> pos(inst.groups, 0);
  for (std::size_t d = 0; d < active.size(); ++d) pos[active[d]] = d;
  const auto incs = hull_increments(inst);

  MckpSolution best = greedy_mckp(inst);  // incumbent
  std::vector<std::uint64_t> bytes(owners, 0);
  std::vector<double> owner_s(owners, 0.0);
  std::vector<std::size_t> chosen;
  double value = 0.0;
  std::uint64_t nodes = 0;

  auto current_seconds = [&] {
    double s = 0.0;
    for (std::size_t k = 0; k < owners; ++k) s += owner_s[k];
    return s;
  };

  auto dfs = [&](auto&& self, std::size_t d) -> void {
    if (++nodes > options.node_limit)
      throw Error(
          fmt::format("exact MCKP: more than {} branch-and-bound nodes ({} groups, {} items): "
                      "the instance is too large for the exact solver",
                      options.node_limit, active.size(), inst.items.size()));
    if (value > best.value) {
      best.value = value;
      best.chosen = chosen;
      best.owner_bytes = bytes;
    }
    if (d == active.size()) return;
    const double rest = inst.budget_s - current_seconds();
    const double bound = value + fill(incs, rest, [&](std::uint32_t g) { return pos[g] >= d; });
    if (bound <= best.value * (1.0 + 1e-12)) return;
    for (std::size_t idx : group_items[active[d]]) {
      const MckpItem& it = inst.items[idx];
      const std::uint64_t old = bytes[it.owner];
      const std::uint64_t nb = old + it.bytes + (old == 0 ? inst.owner_fixed_bytes[it.owner] : 0);
      const double ns = inst.seconds(it.owner, nb);
      double total = 0.0;
      for (std::size_t k = 0; k < owners; ++k) total += (k == it.owner) ? ns : owner_s[k];
      if (!within_budget(total, inst.budget_s)) continue;  // (5c)
      const double old_s = owner_s[it.owner];
      bytes[it.owner] = nb;
      owner_s[it.owner] = ns;
      value += it.value;
      chosen.push_back(idx);
      self(self, d + 1);
      chosen.pop_back();
      value -= it.value;
      bytes[it.owner] = old;
      owner_s[it.owner] = old_s;
    }
    self(self, d + 1);  // group left empty
  };
  dfs(dfs, 0);
  // Recompute the value from the chosen items (the running sum drifts by rounding).
  best.value = 0.0;
  for (std::size_t idx : best.chosen) best.value += inst.items[idx].value;
  best.seconds = total_seconds(inst, best.owner_bytes);
  return best;
}

}  // namespace lde::comm
