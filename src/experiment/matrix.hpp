#pragma once
// Private to the runner: the paper's table matrix (docs/experiments.md) — every run (domain, setup,
// method, seed, variant) with the stages it needs (data, source, CP teacher, labels, adapt, eval),
// and which runs fill each cell of Tables I–V and L.

#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "lde/adapt/method.hpp"
#include "lde/labels/fov_filter.hpp"
#include "workspace.hpp"

namespace lde::experiment {

/// What an adaptation run varies beyond method, setup and seed (Tables III–V, L).
struct Variant {
  std::string sharing;                                 // empty: the method's
  double budget_ms = adapt::LabelOptions{}.budget_ms;  // T
  double tau = adapt::LabelOptions{}.score_threshold;  // τ
  std::array<double, 2> eps{labels::ShrinkOptions{}.eps_max,
                            labels::ShrinkOptions{}.eps_min};  // eq. (7)
  std::optional<bool> fov;                                     // unset: the method's
  bool curriculum = true;
  std::optional<double> lr;  // unset: the config's adapt.lr
};
nlohmann::ordered_json to_json(const Variant& v);

struct Run {
  std::string domain, setup;
  const adapt::AdaptMethod* method = nullptr;
  std::uint64_t seed = 0;
  Variant variant;
  int labels = -1, adapt = -1, eval = -1;  // stage indices (labels: -1 when it has none)
};

/// Runs per table cell, by method name.
struct Matrix {
  std::vector<Run> runs;
  std::map<std::string, int> data_of_domain;  // domain → its data stage
  std::map<std::tuple<std::string, std::string, std::string>, std::vector<int>>
      table1;                                                              // domain, setup, method
  std::map<std::string, std::vector<int>> ablation;                        // "fs,fov,ccl" → runs
  std::map<std::pair<std::string, double>, std::vector<int>> budget;       // domain, T
  std::map<std::tuple<double, double, double>, std::vector<int>> tau_eps;  // τ, ε_max, ε_min
  std::map<std::pair<std::string, double>, std::vector<int>> lr;           // method, rate

  /// Table I's runs of a cell, or nullptr.
  const std::vector<int>* cell(const std::string& domain, const std::string& setup,
                               std::string_view method) const;
};

/// Plans every stage of the experiment into ws.plan; the runs and their cells.
Matrix plan_matrix(Workspace& ws);

/// The label options of a run: its variant over the config's `labels:`.
adapt::LabelOptions label_options(const ExperimentConfig& config, const Run& run);
/// The adaptation options of a run: its variant over the config's `adapt:` (the run-time fields —
/// device, time box, stop, resume — are the stage's).
adapt::AdaptOptions adapt_options(const ExperimentConfig& config, const Run& run);
/// The variant of Table I's runs: the config's own options.
Variant base_variant(const ExperimentConfig& config);

}  // namespace lde::experiment
