#pragma once
// Private to the runner: what every stage body of one `lde experiment` call shares — the config,
// the run's options, the artefact store, the plan, the profile, the datasets opened from the store.

#include <chrono>
#include <filesystem>
#include <map>
#include <memory>
#include <string>

#include "lde/core/dataset.hpp"
#include "lde/experiment/config.hpp"
#include "lde/experiment/runner.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/train.hpp"
#include "lde/pipeline/plan.hpp"
#include "lde/pipeline/store.hpp"

namespace lde::experiment {

class Workspace {
 public:
  Workspace(const ExperimentConfig& config, const RunOptions& options);

  const ExperimentConfig& config;
  const RunOptions& options;
  pipeline::Store store;
  pipeline::Plan plan;
  nn::DetectorConfig profile;
  std::string profile_digest;  // FNV-1a of the profile's YAML (source and CP recipes)

  /// The dataset a data stage wrote (opened once).
  const core::Dataset& dataset(int data_stage);
  /// A stage's artefact: its shipped file, or `file` in its store directory.
  std::filesystem::path artefact(int stage, const char* file) const;
  std::chrono::steady_clock::time_point t0() const { return t0_; }
  double elapsed() const;
  /// What is left of the time box (0: none); throws pipeline::Stopped when it is spent.
  double remaining_s() const;
  /// Throws pipeline::Stopped for a training that stopped at the time box or on Ctrl-C.
  void stopped_if(nn::StopReason reason) const;

 private:
  std::chrono::steady_clock::time_point t0_;
  std::map<int, std::unique_ptr<core::Dataset>> datasets_;
};

}  // namespace lde::experiment
