#pragma once
// The options `lde labels` and `lde adapt` share: which method, which models, which data, and how
// the pseudo labels are made (docs/methods.md).
#include <CLI/CLI.hpp>
#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "../data_args.hpp"
#include "lde/adapt/labels.hpp"
#include "lde/adapt/method.hpp"
#include "lde/core/error.hpp"

namespace lde::cli::adapt_args {

struct LabelArgs : DataArgs {
  LabelArgs() { split = "train"; }  // the adaptation split
  std::string method;
  std::string model;
  std::string cp_model;
  std::string sharing;  // empty: the method's policy
  std::string budget_ms = "300";
  bool no_fov_filter = false;
  bool fov_filter = false;
  std::string cache;  // label cache directory
  bool no_cache = false;
  int threads = 0;
  std::string device = "cpu";
  lde::adapt::LabelOptions options;
};

inline double parse_budget(const std::string& s) {
  if (s == "inf" || s == "none") return std::numeric_limits<double>::infinity();
  std::size_t used = 0;
  double v = -1;
  try {
    v = std::stod(s, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != s.size() || !(v >= 0) || !std::isfinite(v)) {
    throw UsageError("--budget-ms: '" + s + "' is not a latency in ms >= 0 or 'inf'");
  }
  return v;
}

/// `with_split`: `lde labels` may make labels of another split; `lde adapt` adapts on the
/// adaptation split only.
inline void add_label_options(CLI::App& app, LabelArgs& a, bool with_split = false) {
  app.add_option("--method", a.method, "Adaptation method: " + lde::adapt::method_names())
      ->required();
  app.add_option("--model", a.model, "The learner's source-trained PointPillars checkpoint")
      ->required();
  app.add_option("--cp-model", a.cp_model,
                 "The CP teacher (lde train-cp); lde, lde-full, cp4adaptation");
  DataHelp help;
  help.data = "Target dataset: a directory or sim:PRESET[:SEED]";
  help.split = with_split ? "Split (the adaptation split is train)" : "";
  help.limit = with_split ? "Only the first N frames of the split (0: all)"
                          : "Only the first N adaptation frames (0: all)";
  add_data_options(app, a, help);
  app.add_option("--sharing", a.sharing,
                 "Feature sharing: greedy, random, where2comm, full, all (default: the method's; "
                 "random is Table III's ablation)")
      ->check(CLI::IsMember({"greedy", "random", "where2comm", "full", "all"}));
  app.add_option("--budget-ms", a.budget_ms, "Latency budget T in ms (or inf)")
      ->capture_default_str();
  app.add_option("--share-seed", a.options.share_seed, "Seed of the random policy")
      ->capture_default_str();
  app.add_option("--fading-seed", a.options.fading_seed, "Seed of the Rayleigh fading")
      ->capture_default_str();
  app.add_option("--tau", a.options.score_threshold, "CP label score threshold tau (paper: 0.25)")
      ->capture_default_str();
  app.add_flag("--no-fov-filter", a.no_fov_filter, "Ablation: no FoV filter on the CP labels");
  app.add_flag("--fov-filter", a.fov_filter, "FoV-filter the CP labels even for cp4adaptation");
  app.add_option("--eps-max", a.options.filter.fov.eps.eps_max, "epsilon_max of eq. (7)")
      ->capture_default_str();
  app.add_option("--eps-min", a.options.filter.fov.eps.eps_min, "epsilon_min of eq. (7)")
      ->capture_default_str();
  app.add_option("--st-positive", a.options.st_positive, "st: score >= this is a label")
      ->capture_default_str();
  app.add_option("--st-ignore", a.options.st_ignore,
                 "st: scores in [this, st-positive) are ignored")
      ->capture_default_str();
  app.add_option(
      "--cache", a.cache,
      "Cache directory of detections and labels (default: .lde-cache beside the output)");
  app.add_flag("--no-cache", a.no_cache, "Neither read nor write the cache");
  app.add_option("--threads", a.threads, "LibTorch threads (0: all hardware threads)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--device", a.device, "cpu, cuda, cuda:N")->capture_default_str();
}

/// The label options with the flags applied; UsageError for combinations that mean nothing.
inline lde::adapt::LabelOptions label_options(LabelArgs& a, const lde::adapt::AdaptMethod& m) {
  auto o = a.options;
  o.sharing = a.sharing;
  o.budget_ms = parse_budget(a.budget_ms);
  if (a.no_fov_filter && a.fov_filter)
    throw UsageError("--fov-filter and --no-fov-filter exclude each other");
  if (a.no_fov_filter) o.fov_filter = false;
  if (a.fov_filter) o.fov_filter = true;
  if (!m.traits().cp_model) {
    if (!a.cp_model.empty()) {
      throw UsageError("--cp-model: --method " + std::string(m.name()) +
                       " does not use a CP model");
    }
    if (!a.sharing.empty() || a.no_fov_filter || a.fov_filter) {
      throw UsageError(
          "--sharing/--fov-filter apply to the CP methods (lde, lde-full, cp4adaptation) only");
    }
  } else if (a.cp_model.empty()) {
    throw UsageError("--method " + std::string(m.name()) + " needs --cp-model (the CP teacher)");
  }
  lde::adapt::validate(o);
  return o;
}

}  // namespace lde::cli::adapt_args
