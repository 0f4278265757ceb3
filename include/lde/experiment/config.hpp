#pragma once
// An experiment: what `lde experiment --config FILE` runs (docs/experiments.md). The YAML file is
// read strictly: an unknown key, a missing one, a wrong type or an out-of-range value is a
// ConfigError naming the file, the key path and the line, before any work starts.
// configs/experiments/ holds tiny.yaml (CI), demo.yaml (the README's main job) and paper.yaml (the
// full matrix).

#include <array>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lde/adapt/adapt.hpp"
#include "lde/adapt/method.hpp"
#include "lde/core/options.hpp"

namespace lde::experiment {

/// A simulated dataset: `sim:PRESET:SEED` at a chosen size (0: the preset's default).
struct SimData {
  std::string preset;
  std::uint64_t seed = 0;
  int sequences = 0;
  int frames = 0;  // per sequence
};

/// The learner's source detector: one training run on the source domain; each setup of Table I is
/// the run's checkpoint at a step count (docs/models.md: setup 2 trained to acceptance, setup 1
/// earlier).
struct SourceSpec {
  SimData data{"source"};
  int epochs = 200;                                          // the run's epoch limit
  std::vector<std::pair<std::string, std::int64_t>> setups;  // name -> steps, e.g. setup2: 1643
};

/// The CP teacher: learning-rate stages of `lde train-cp` from the source detector of `init_setup`.
struct CpStage {
  double lr = 0;
  std::int64_t steps = 0;  // the stage's global step count (each stage starts at 0)
};
struct CpSpec {
  SimData data{"source"};
  int epochs = 20;
  std::string init_setup = "setup2";
  std::vector<CpStage> stages;
};

/// The adaptation options of every run (adapt::AdaptOptions' keys: epochs, lr, the curriculum, ...;
/// the tables vary the rate and the curriculum switch) and the test split's frame limit.
struct AdaptSpec : adapt::AdaptOptions {
  std::size_t test_limit = 0;  // first N test frames (0: all)
};
void describe(opt::Fields<AdaptSpec>& f);

/// Which tables beyond Table I, and their grids (the paper's values by default).
struct TablesSpec {
  bool label_quality = true;  // Table II
  bool ablation = true;       // Table III (on `focus_domain`, `focus_setup`)
  std::vector<double> budgets_ms{10, 30, 100, 300, 500};            // Table IV (empty: none)
  std::vector<double> taus{0.15, 0.25, 0.35};                       // Table V (empty: none)
  std::vector<std::array<double, 2>> eps{{0.95, 0.8}, {1.0, 1.0}};  // Table V: (ε_max, ε_min)
  /// Learning-rate sensitivity (not a table of the paper, which calls LDE "hyperparameter-
  /// insensitive"): st, cp4adaptation and lde at each rate, val AP@0.5 of the last epoch (empty:
  /// none).
  std::vector<double> lrs;
  std::string focus_domain;  // Tables III and V; default: the first domain
  std::string focus_setup;   // Tables III–V; default: the last setup
};

struct BootstrapSpec {
  int replicates = 1000;
  std::uint64_t seed = 0;
};

struct ExperimentConfig {
  std::string name;
  std::filesystem::path file;  // where it was read from (messages; the shipped-models lookup)
  std::string profile = "quick";
  std::vector<std::uint64_t> seeds{0};
  SourceSpec source;
  CpSpec cp;
  std::vector<std::pair<std::string, SimData>> domains;  // target domains, in table order
  std::vector<std::string> setups;                       // setups adapted from, in table order
  std::vector<const adapt::AdaptMethod*> methods;        // Table I rows, in order
  AdaptSpec adapt;
  adapt::LabelOptions
      labels;  // how every method's labels are made; the tables vary T, τ, ε, sharing
  TablesSpec tables;
  BootstrapSpec bootstrap;
};

/// The methods Table L varies (tables.lrs), in its row order.
inline constexpr std::array<std::string_view, 3> kLrTableMethods{"st", "cp4adaptation", "lde"};

/// Reads and validates an experiment file; ConfigError(file, key path, reason with line).
ExperimentConfig load_experiment_config(const std::filesystem::path& file);
/// The same from text; `source` names it in errors.
ExperimentConfig parse_experiment_config(const std::string& yaml, const std::string& source);
/// Cross-field checks (setups named by cp.init_setup and tables exist, ranges); ConfigError.
void validate(const ExperimentConfig& config);

nlohmann::ordered_json to_json(const SimData& d);
nlohmann::ordered_json to_json(const ExperimentConfig& c);
/// "sim:PRESET:SEED (S×F)" for messages.
std::string describe(const SimData& d);

}  // namespace lde::experiment
