#pragma once
// The options `lde labels` and `lde adapt` share: which method, which models, which data, and how
// the pseudo labels are made (docs/methods.md).
#include <CLI/CLI.hpp>
#include <memory>
#include <string>

#include "../data_args.hpp"
#include "../options_cli.hpp"
#include "lde/adapt/labels.hpp"
#include "lde/adapt/method.hpp"
#include "lde/adapt/options.hpp"
#include "lde/core/error.hpp"

namespace lde::cli::adapt_args {

struct LabelArgs : DataArgs {
  LabelArgs() { split = "train"; }  // the adaptation split
  std::string method;
  std::string model;
  std::string cp_model;
  std::string cache;  // label cache directory
  bool no_cache = false;
  int threads = 0;
  std::string device = "cpu";
  /// Every option of how labels are made, one flag per field of its schema
  /// (include/lde/adapt/options.hpp): --sharing, --budget-ms, --tau, --fov-filter /
  /// --no-fov-filter,
  /// --filter-fov-eps-eps-max, --st-positive, --cpd-..., --dota-...
  lde::adapt::LabelOptions options;
};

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
  lde::cli::add_fields(app, a.options, "", "Label options");
  app.add_option(
      "--cache", a.cache,
      "Cache directory of detections and labels (default: .lde-cache beside the output)");
  app.add_flag("--no-cache", a.no_cache, "Neither read nor write the cache");
  app.add_option("--threads", a.threads, "LibTorch threads (0: all hardware threads)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--device", a.device, "cpu, cuda, cuda:N")->capture_default_str();
}

/// The label options as the flags set them; UsageError for combinations that mean nothing.
inline lde::adapt::LabelOptions label_options(LabelArgs& a, const lde::adapt::AdaptMethod& m) {
  lde::cli::check_fields(a.options);
  const auto& o = a.options;
  if (!m.traits().cp_model) {
    if (!a.cp_model.empty()) {
      throw UsageError("--cp-model: --method " + std::string(m.name()) +
                       " does not use a CP model");
    }
    if (!o.sharing.empty() || o.fov_filter) {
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
