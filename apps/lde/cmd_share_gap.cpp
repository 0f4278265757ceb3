// lde share-gap: how far the greedy feature selection is from optimal, on random instances with
// the structure of real utility maps (comm/synthetic.hpp). Reports utility(greedy)/exact where
// the exact solver finishes (small instances) and utility(greedy)/LP bound everywhere.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>

#include "command.hpp"
#include "lde/comm/mckp.hpp"
#include "lde/comm/sharing.hpp"
#include "lde/comm/synthetic.hpp"
#include "lde/core/error.hpp"
#include "lde/core/progress.hpp"
#include "lde/io/atomic_file.hpp"

namespace {

struct Options {
  int instances = 100;
  int cavs = 3;
  std::vector<int> grid{32, 32};
  int cell = 8;
  double res_m = 3.2;  // 32×32 grids of 3.2 m: the paper's 102.4 m scene, 16 cells (small MCKP)
  int channels = 64;
  std::string dtype = "fp32";
  std::optional<double> budget_ms;
  double budget_fraction = 0.3;
  double background = 0.0;
  std::uint64_t seed = 0;
  std::string exact = "auto";
  std::uint64_t node_limit = 20'000'000;
  std::string json_out;
};

struct Stats {
  std::vector<double> values;
  void add(double v) { values.push_back(v); }
  double mean() const {
    double s = 0;
    for (double v : values) s += v;
    return values.empty() ? NAN : s / values.size();
  }
  double min() const {
    return values.empty() ? NAN : *std::min_element(values.begin(), values.end());
  }
  nlohmann::json json() const {
    return {{"n", values.size()},
            {"mean", values.empty() ? nlohmann::json() : nlohmann::json(mean())},
            {"min", values.empty() ? nlohmann::json() : nlohmann::json(min())}};
  }
};

int run(const Options& opt) {
  if (opt.instances < 1) throw lde::UsageError("--instances must be >= 1");
  if (opt.cavs < 1) throw lde::UsageError("--cavs must be >= 1");
  if (opt.grid.size() != 2 || opt.grid[0] < 1 || opt.grid[1] < 1)
    throw lde::UsageError("--grid takes two sizes >= 1");
  if (opt.cell < 1) throw lde::UsageError("--cell must be >= 1");
  if (!(opt.res_m > 0)) throw lde::UsageError("--res-m must be > 0");
  if (opt.budget_ms && !(*opt.budget_ms >= 0)) throw lde::UsageError("--budget-ms must be >= 0");
  if (!(opt.budget_fraction > 0)) throw lde::UsageError("--budget-fraction must be > 0");
  if (!(opt.background >= 0 && opt.background < 1))
    throw lde::UsageError("--background must be in [0, 1)");
  if (opt.exact != "auto" && opt.exact != "on" && opt.exact != "off")
    throw lde::UsageError("--exact must be auto, on or off");

  lde::comm::SyntheticOptions so;
  so.grid_h = opt.grid[0];
  so.grid_w = opt.grid[1];
  so.res_m = opt.res_m;
  so.cavs = opt.cavs;
  so.channels = opt.channels;
  so.background = opt.background;
  lde::comm::SharingOptions sh;
  sh.cell_h = sh.cell_w = opt.cell;
  sh.dtype = lde::comm::feature_dtype_from_string(opt.dtype);

  Stats g_exact, g_lp, r_lp, rp_lp, w_lp, exact_lp, greedy_ms, budget_used, budget_ms_stat;
  int greedy_optimal = 0, exact_done = 0, exact_skipped = 0, no_utility = 0,
      greedy_below_random = 0;
  nlohmann::json per_instance = nlohmann::json::array();
  lde::Progress progress("share-gap", static_cast<std::size_t>(opt.instances));
  for (int i = 0; i < opt.instances; ++i) {
    const auto scene =
        lde::comm::make_synthetic_scene(so, opt.seed + static_cast<std::uint64_t>(i));
    const auto in = scene.inputs();
    auto o = sh;
    o.policy = "full";
    const double full_s = lde::comm::select_features(in, o).latency_used_s;
    o.budget_ms = opt.budget_ms ? *opt.budget_ms : opt.budget_fraction * full_s * 1e3;
    budget_ms_stat.add(o.budget_ms);

    o.policy = "greedy";
    const auto t0 = std::chrono::steady_clock::now();
    const auto greedy = lde::comm::select_features(in, o);
    greedy_ms.add(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    o.policy = "random";
    o.seed = opt.seed + static_cast<std::uint64_t>(i);
    const double random = lde::comm::select_features(in, o).utility_captured;
    o.random_positive_only = true;
    const double random_pos = lde::comm::select_features(in, o).utility_captured;
    o.random_positive_only = false;
    o.policy = "where2comm";
    const double w2c = lde::comm::select_features(in, o).utility_captured;
    o.policy = "greedy";
    const auto inst = lde::comm::build_instance(in, o);
    const double lp = lde::comm::lp_upper_bound(inst);
    if (o.budget_ms > 0) budget_used.add(greedy.latency_used_s / (o.budget_ms / 1e3));

    std::optional<double> exact;
    const bool try_exact = opt.exact == "on" || (opt.exact == "auto" && inst.items.size() <= 400);
    if (try_exact) {
      try {
        exact = lde::comm::exact_mckp(inst, {opt.node_limit}).value;
        ++exact_done;
      } catch (const lde::Error&) {
        if (opt.exact == "on") throw;
        ++exact_skipped;
      }
    } else if (opt.exact == "auto") {
      ++exact_skipped;
    }
    const double g = greedy.utility_captured;
    greedy_below_random += g < random_pos;
    if (lp > 0) {
      g_lp.add(g / lp);
      r_lp.add(random / lp);
      rp_lp.add(random_pos / lp);
      w_lp.add(w2c / lp);
      if (exact) {
        exact_lp.add(*exact / lp);
      }
    } else {
      ++no_utility;
    }
    if (exact && *exact > 0) {
      g_exact.add(g / *exact);
      greedy_optimal += g >= *exact * (1 - 1e-9);
    }
    per_instance.push_back({{"seed", opt.seed + i},
                            {"items", inst.items.size()},
                            {"budget_ms", o.budget_ms},
                            {"full_latency_ms", full_s * 1e3},
                            {"greedy", g},
                            {"random", random},
                            {"random_positive_only", random_pos},
                            {"where2comm", w2c},
                            {"exact", exact ? nlohmann::json(*exact) : nlohmann::json()},
                            {"lp_bound", lp},
                            {"available", greedy.utility_available},
                            {"greedy_latency_ms", greedy.latency_used_s * 1e3},
                            {"greedy_cells", greedy.cells_sent}});
    progress.advance();
  }
  progress.finish();

  auto fmt_stat = [](const Stats& s) {
    return s.values.empty()
               ? std::string("n/a")
               : fmt::format("mean {:.4f}  min {:.4f}  (n={})", s.mean(), s.min(), s.values.size());
  };
  std::printf(
      "share-gap: %d instances, %d CAVs, grid %dx%d at %.2f m, cells %dx%d, C=%d %s, budget %s\n",
      opt.instances, opt.cavs, opt.grid[0], opt.grid[1], opt.res_m, opt.cell, opt.cell,
      opt.channels, opt.dtype.c_str(),
      opt.budget_ms ? fmt::format("{} ms", *opt.budget_ms).c_str()
                    : fmt::format("{} x latency of full", opt.budget_fraction).c_str());
  std::printf("  greedy / exact      %s; greedy optimal in %d of %d\n", fmt_stat(g_exact).c_str(),
              greedy_optimal, exact_done);
  std::printf("  exact  / LP bound   %s\n", fmt_stat(exact_lp).c_str());
  std::printf("  greedy / LP bound   %s\n", fmt_stat(g_lp).c_str());
  std::printf("  random / LP bound   %s (all cells), %s (positive cells only)\n",
              fmt_stat(r_lp).c_str(), fmt_stat(rp_lp).c_str());
  std::printf("  where2comm / LP     %s\n", fmt_stat(w_lp).c_str());
  std::printf(
      "  greedy below random (positive only) in %d instances; exact skipped %d; no utility %d\n",
      greedy_below_random, exact_skipped, no_utility);
  std::printf("  greedy selection    %.3f ms mean; budget used %.3f mean; budget %.3f ms mean\n",
              greedy_ms.mean(), budget_used.mean(), budget_ms_stat.mean());

  if (!opt.json_out.empty()) {
    nlohmann::json j = {
        {"command", "share-gap"},
        {"instances", opt.instances},
        {"cavs", opt.cavs},
        {"grid", opt.grid},
        {"cell", opt.cell},
        {"res_m", opt.res_m},
        {"background", opt.background},
        {"channels", opt.channels},
        {"dtype", opt.dtype},
        {"budget_ms", opt.budget_ms ? nlohmann::json(*opt.budget_ms) : nlohmann::json()},
        {"budget_fraction_of_full",
         opt.budget_ms ? nlohmann::json() : nlohmann::json(opt.budget_fraction)},
        {"seed", opt.seed},
        {"greedy_over_exact", g_exact.json()},
        {"greedy_optimal", greedy_optimal},
        {"exact_solved", exact_done},
        {"exact_skipped", exact_skipped},
        {"exact_over_lp", exact_lp.json()},
        {"greedy_over_lp", g_lp.json()},
        {"random_over_lp", r_lp.json()},
        {"random_positive_only_over_lp", rp_lp.json()},
        {"where2comm_over_lp", w_lp.json()},
        {"greedy_below_random_positive_only", greedy_below_random},
        {"greedy_ms", greedy_ms.json()},
        {"per_instance", per_instance}};
    lde::io::write_file_atomic(opt.json_out, j.dump(2) + "\n");
  }
  return 0;
}

lde::cli::Register reg{
    "share-gap",
    "Optimality gap of the greedy feature selection (problem 5) on random sparse-blob instances",
    [](CLI::App& app) {
      auto opt = std::make_shared<Options>();
      app.add_option("--instances", opt->instances, "number of random instances")
          ->capture_default_str();
      app.add_option("--cavs", opt->cavs, "CAVs per instance")->capture_default_str();
      app.add_option("--grid", opt->grid, "grid H W (the learner's BEV map)")
          ->expected(2)
          ->capture_default_str();
      app.add_option("--cell", opt->cell, "cell size a (a x a grids)")->capture_default_str();
      app.add_option("--res-m", opt->res_m, "metres per grid (sets object density and blob size)")
          ->capture_default_str();
      app.add_option("--channels", opt->channels, "feature channels C on the wire")
          ->capture_default_str();
      app.add_option("--dtype", opt->dtype, "fp32 or fp16 on the wire")->capture_default_str();
      app.add_option("--budget-ms", opt->budget_ms,
                     "latency budget T in ms (default: --budget-fraction)");
      app.add_option("--budget-fraction", opt->budget_fraction,
                     "T as a fraction of the latency `full` needs on each instance")
          ->capture_default_str();
      app.add_option("--background", opt->background,
                     "confidence floor U(0, B) on every grid (real sigmoid maps are never 0)")
          ->capture_default_str();
      app.add_option("--seed", opt->seed, "seed of the first instance (instance i uses seed + i)")
          ->capture_default_str();
      app.add_option("--exact", opt->exact, "exact solver: auto (<= 400 items), on, off")
          ->capture_default_str();
      app.add_option("--node-limit", opt->node_limit, "branch-and-bound nodes per exact solve")
          ->capture_default_str();
      app.add_option("--json", opt->json_out, "write the summary and per-instance values as JSON");
      return [opt] { return run(*opt); };
    }};

}  // namespace
