#include "lde/comm/share_gap.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "lde/comm/mckp.hpp"
#include "lde/core/error.hpp"

namespace lde::comm {

void ShareGapOptions::validate() const {
  if (instances < 1) throw UsageError("--instances must be >= 1");
  if (scene.cavs < 1) throw UsageError("--cavs must be >= 1");
  if (scene.grid_h < 1 || scene.grid_w < 1) throw UsageError("--grid takes two sizes >= 1");
  if (sharing.cell_h < 1 || sharing.cell_w < 1) throw UsageError("--cell must be >= 1");
  if (!(scene.res_m > 0)) throw UsageError("--res-m must be > 0");
  if (budget_ms && !(*budget_ms >= 0)) throw UsageError("--budget-ms must be >= 0");
  if (!(budget_fraction > 0)) throw UsageError("--budget-fraction must be > 0");
  if (!(scene.background >= 0 && scene.background < 1)) throw UsageError("--background must be in [0, 1)");
}

double GapStat::mean() const {
  double s = 0;
  for (double v : values) s += v;
  return values.empty() ? NAN : s / values.size();
}

double GapStat::min() const { return values.empty() ? NAN : *std::min_element(values.begin(), values.end()); }

ShareGapResult share_gap(const ShareGapOptions& opt, Progress* progress) {
  opt.validate();
  ShareGapResult r;
  for (int i = 0; i < opt.instances; ++i) {
    const std::uint64_t seed = opt.seed + static_cast<std::uint64_t>(i);
    const auto scene = make_synthetic_scene(opt.scene, seed);
    const auto in = scene.inputs();
    SharingOptions o = opt.sharing;
    o.policy = "full";
    const double full_s = select_features(in, o).latency_used_s;
    o.budget_ms = opt.budget_ms ? *opt.budget_ms : opt.budget_fraction * full_s * 1e3;
    r.budget_ms.add(o.budget_ms);

    o.policy = "greedy";
    const auto t0 = std::chrono::steady_clock::now();
    const auto greedy = select_features(in, o);
    r.greedy_ms.add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    o.policy = "random";
    o.seed = seed;
    const double random = select_features(in, o).utility_captured;
    o.random_positive_only = true;
    const double random_pos = select_features(in, o).utility_captured;
    o.random_positive_only = false;
    o.policy = "where2comm";
    const double w2c = select_features(in, o).utility_captured;
    o.policy = "greedy";
    const auto inst = build_instance(in, o);
    const double lp = lp_upper_bound(inst);
    if (o.budget_ms > 0) r.budget_used.add(greedy.latency_used_s / (o.budget_ms / 1e3));

    std::optional<double> exact;
    const bool try_exact = opt.exact == ShareGapOptions::Exact::on ||
                           (opt.exact == ShareGapOptions::Exact::automatic && inst.items.size() <= 400);
    if (try_exact) {
      try {
        exact = exact_mckp(inst, {opt.node_limit}).value;
        ++r.exact_solved;
      } catch (const Error&) {
        if (opt.exact == ShareGapOptions::Exact::on) throw;
        ++r.exact_skipped;
      }
    } else if (opt.exact == ShareGapOptions::Exact::automatic) {
      ++r.exact_skipped;
    }
    const double g = greedy.utility_captured;
    r.greedy_below_random_positive_only += g < random_pos;
    if (lp > 0) {
      r.greedy_over_lp.add(g / lp);
      r.random_over_lp.add(random / lp);
      r.random_positive_only_over_lp.add(random_pos / lp);
      r.where2comm_over_lp.add(w2c / lp);
      if (exact) r.exact_over_lp.add(*exact / lp);
    } else {
      ++r.no_utility;
    }
    if (exact && *exact > 0) {
      r.greedy_over_exact.add(g / *exact);
      r.greedy_optimal += g >= *exact * (1 - 1e-9);
    }
    ShareGapInstance s;
    s.seed = seed;
    s.items = inst.items.size();
    s.budget_ms = o.budget_ms;
    s.full_latency_ms = full_s * 1e3;
    s.greedy = g;
    s.random = random;
    s.random_positive_only = random_pos;
    s.where2comm = w2c;
    s.exact = exact;
    s.lp_bound = lp;
    s.available = greedy.utility_available;
    s.greedy_latency_ms = greedy.latency_used_s * 1e3;
    s.greedy_cells = greedy.cells_sent;
    r.instances.push_back(s);
    if (progress) progress->advance();
  }
  return r;
}

namespace {

nlohmann::json stat_json(const GapStat& s) {
  return {{"n", s.values.size()},
          {"mean", s.values.empty() ? nlohmann::json() : nlohmann::json(s.mean())},
          {"min", s.values.empty() ? nlohmann::json() : nlohmann::json(s.min())}};
}

std::string stat_text(const GapStat& s) {
  return s.values.empty() ? std::string("n/a")
                          : fmt::format("mean {:.4f}  min {:.4f}  (n={})", s.mean(), s.min(), s.values.size());
}

}  // namespace

nlohmann::json to_json(const ShareGapOptions& opt, const ShareGapResult& r) {
  nlohmann::json per = nlohmann::json::array();
  for (const auto& s : r.instances) {
    per.push_back({{"seed", s.seed},
                   {"items", s.items},
                   {"budget_ms", s.budget_ms},
                   {"full_latency_ms", s.full_latency_ms},
                   {"greedy", s.greedy},
                   {"random", s.random},
                   {"random_positive_only", s.random_positive_only},
                   {"where2comm", s.where2comm},
                   {"exact", s.exact ? nlohmann::json(*s.exact) : nlohmann::json()},
                   {"lp_bound", s.lp_bound},
                   {"available", s.available},
                   {"greedy_latency_ms", s.greedy_latency_ms},
                   {"greedy_cells", s.greedy_cells}});
  }
  return {{"command", "share-gap"},
          {"instances", opt.instances},
          {"cavs", opt.scene.cavs},
          {"grid", {opt.scene.grid_h, opt.scene.grid_w}},
          {"cell", opt.sharing.cell_h},
          {"res_m", opt.scene.res_m},
          {"background", opt.scene.background},
          {"channels", opt.scene.channels},
          {"dtype", std::string(to_string(opt.sharing.dtype))},
          {"budget_ms", opt.budget_ms ? nlohmann::json(*opt.budget_ms) : nlohmann::json()},
          {"budget_fraction_of_full", opt.budget_ms ? nlohmann::json() : nlohmann::json(opt.budget_fraction)},
          {"seed", opt.seed},
          {"greedy_over_exact", stat_json(r.greedy_over_exact)},
          {"greedy_optimal", r.greedy_optimal},
          {"exact_solved", r.exact_solved},
          {"exact_skipped", r.exact_skipped},
          {"exact_over_lp", stat_json(r.exact_over_lp)},
          {"greedy_over_lp", stat_json(r.greedy_over_lp)},
          {"random_over_lp", stat_json(r.random_over_lp)},
          {"random_positive_only_over_lp", stat_json(r.random_positive_only_over_lp)},
          {"where2comm_over_lp", stat_json(r.where2comm_over_lp)},
          {"greedy_below_random_positive_only", r.greedy_below_random_positive_only},
          {"greedy_ms", stat_json(r.greedy_ms)},
          {"per_instance", per}};
}

std::string format_share_gap(const ShareGapOptions& opt, const ShareGapResult& r) {
  std::string s = fmt::format("share-gap: {} instances, {} CAVs, grid {}x{} at {:.2f} m, cells {}x{}, C={} {}, budget {}\n",
                              opt.instances, opt.scene.cavs, opt.scene.grid_h, opt.scene.grid_w, opt.scene.res_m,
                              opt.sharing.cell_h, opt.sharing.cell_w, opt.scene.channels, to_string(opt.sharing.dtype),
                              opt.budget_ms ? fmt::format("{} ms", *opt.budget_ms)
                                            : fmt::format("{} x latency of full", opt.budget_fraction));
  s += fmt::format("  greedy / exact      {}; greedy optimal in {} of {}\n", stat_text(r.greedy_over_exact),
                   r.greedy_optimal, r.exact_solved);
  s += fmt::format("  exact  / LP bound   {}\n", stat_text(r.exact_over_lp));
  s += fmt::format("  greedy / LP bound   {}\n", stat_text(r.greedy_over_lp));
  s += fmt::format("  random / LP bound   {} (all cells), {} (positive cells only)\n", stat_text(r.random_over_lp),
                   stat_text(r.random_positive_only_over_lp));
  s += fmt::format("  where2comm / LP     {}\n", stat_text(r.where2comm_over_lp));
  s += fmt::format("  greedy below random (positive only) in {} instances; exact skipped {}; no utility {}\n",
                   r.greedy_below_random_positive_only, r.exact_skipped, r.no_utility);
  s += fmt::format("  greedy selection    {:.3f} ms mean; budget used {:.3f} mean; budget {:.3f} ms mean\n",
                   r.greedy_ms.mean(), r.budget_used.mean(), r.budget_ms.mean());
  return s;
}

}  // namespace lde::comm
