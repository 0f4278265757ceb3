// lde share-gap: how far the greedy feature selection is from optimal, on random instances with
// the structure of real utility maps (comm/share_gap.hpp). Reports utility(greedy)/exact where
// the exact solver finishes (small instances) and utility(greedy)/LP bound everywhere.
#include <cstdio>
#include <optional>

#include "command.hpp"
#include "lde/comm/share_gap.hpp"
#include "lde/core/error.hpp"
#include "lde/core/progress.hpp"
#include "lde/io/atomic_file.hpp"

namespace {

struct Args {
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

int run(const Args& a) {
  if (a.grid.size() != 2) throw lde::UsageError("--grid takes two sizes >= 1");
  lde::comm::ShareGapOptions o;
  o.instances = a.instances;
  o.scene.grid_h = a.grid[0];
  o.scene.grid_w = a.grid[1];
  o.scene.res_m = a.res_m;
  o.scene.cavs = a.cavs;
  o.scene.channels = a.channels;
  o.scene.background = a.background;
  o.sharing.cell_h = o.sharing.cell_w = a.cell;
  o.sharing.dtype = lde::comm::feature_dtype_from_string(a.dtype);
  o.budget_ms = a.budget_ms;
  o.budget_fraction = a.budget_fraction;
  o.seed = a.seed;
  o.exact = a.exact == "on" ? lde::comm::ShareGapOptions::Exact::on
            : a.exact == "off" ? lde::comm::ShareGapOptions::Exact::off
                               : lde::comm::ShareGapOptions::Exact::automatic;
  o.node_limit = a.node_limit;
  o.validate();

  lde::Progress progress("share-gap", static_cast<std::size_t>(o.instances));
  const auto r = lde::comm::share_gap(o, &progress);
  progress.finish();
  std::fputs(lde::comm::format_share_gap(o, r).c_str(), stdout);
  if (!a.json_out.empty()) lde::io::write_file_atomic(a.json_out, lde::comm::to_json(o, r).dump(2) + "\n");
  return 0;
}

lde::cli::Register reg{
    "share-gap",
    "Optimality gap of the greedy feature selection (problem 5) on random sparse-blob instances",
    [](CLI::App& app) {
      auto a = std::make_shared<Args>();
      app.add_option("--instances", a->instances, "number of random instances")->capture_default_str();
      app.add_option("--cavs", a->cavs, "CAVs per instance")->capture_default_str();
      app.add_option("--grid", a->grid, "grid H W (the learner's BEV map)")->expected(2)->capture_default_str();
      app.add_option("--cell", a->cell, "cell size a (a x a grids)")->capture_default_str();
      app.add_option("--res-m", a->res_m, "metres per grid (sets object density and blob size)")->capture_default_str();
      app.add_option("--channels", a->channels, "feature channels C on the wire")->capture_default_str();
      app.add_option("--dtype", a->dtype, "fp32 or fp16 on the wire")->capture_default_str();
      app.add_option("--budget-ms", a->budget_ms, "latency budget T in ms (default: --budget-fraction)");
      app.add_option("--budget-fraction", a->budget_fraction,
                     "T as a fraction of the latency `full` needs on each instance")
          ->capture_default_str();
      app.add_option("--background", a->background,
                     "confidence floor U(0, B) on every grid (real sigmoid maps are never 0)")
          ->capture_default_str();
      app.add_option("--seed", a->seed, "seed of the first instance (instance i uses seed + i)")->capture_default_str();
      app.add_option("--exact", a->exact, "exact solver: auto (<= 400 items), on, off")
          ->capture_default_str()
          ->check(CLI::IsMember({"auto", "on", "off"}));
      app.add_option("--node-limit", a->node_limit, "branch-and-bound nodes per exact solve")->capture_default_str();
      app.add_option("--json", a->json_out, "write the summary and per-instance values as JSON");
      return [a] { return run(*a); };
    }};

}  // namespace
