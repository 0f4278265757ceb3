#pragma once
// A plan of stages (docs/experiments.md): each stage has a kind, a key, what produced it, its
// inputs (the stages it depends on) and a body that writes its artefacts into its store directory.
// The plan knows each stage's state against a store; executors (executor.hpp) run it. Torch-free.

#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "lde/pipeline/store.hpp"

namespace lde::pipeline {

/// Thrown by a stage body that stopped at a checkpoint (time box, Ctrl-C): the run ends resumably.
struct Stopped {
  std::string why;  // "time box", "interrupted"
};

struct Stage {
  std::string kind, key, name;  // key: stage_key(what); name: what it is, for people
  nlohmann::ordered_json what;  // the inputs the key hashes (kept in done.json)
  double estimate_s = 0;
  std::filesystem::path shipped;  // the artefact is this file (models/): nothing to run
  std::string partial;            // a file whose presence means a checkpoint to resume
  /// Writes the artefacts into `dir`; returns their names relative to it. Throws Stopped.
  std::function<std::vector<std::string>(const std::filesystem::path& dir)> run;
  /// The stages it needs complete first. Plan::add adds every stage whose key `what` names.
  std::vector<int> deps;
};

enum class StageState { cached, shipped, partial, to_run };
std::string_view to_string(StageState s);  // "cached", "shipped", "partial", "to run"

struct PlannedStage {
  std::string kind;
  std::string key;
  std::string name;
  std::string state;  // to_string(StageState)
  double estimate_s = 0;
};

class Plan {
 public:
  /// Adds `s` (once: a stage of the same kind and key returns the existing index) after its
  /// inputs; returns its index.
  int add(Stage s);
  std::size_t size() const { return stages_.size(); }
  const Stage& operator[](int i) const { return stages_.at(static_cast<std::size_t>(i)); }
  const std::vector<Stage>& stages() const { return stages_; }
  /// The stage "KIND/KEY", or -1.
  int find(const std::string& id) const;
  /// The stage of this key, or -1.
  int find_key(const std::string& key) const;

  StageState state(int i, Store& store) const;
  std::vector<PlannedStage> states(Store& store) const;
  /// Estimated seconds from each stage to the end of its longest chain of dependants (stages
  /// `done` count 0): executors start the head of the longest chain first.
  std::vector<double> chains(const std::vector<bool>& done) const;

 private:
  std::vector<Stage> stages_;
  std::map<std::string, int> by_id_;   // kind/key -> stage
  std::map<std::string, int> by_key_;  // key -> stage
};

/// The plan as text: one line per stage (state, kind, name), then the counts and the estimate.
std::string format_plan(const std::vector<PlannedStage>& plan);
std::string format_duration_s(double seconds);

}  // namespace lde::pipeline
