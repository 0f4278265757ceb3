#pragma once
// The experiment runner (docs/experiments.md): every stage of an experiment — simulated datasets,
// source pretraining (setups), the CP teacher, each method's pseudo labels, each adaptation run,
// each evaluation — is an artefact under OUT/store/<kind>/<key>/, the key a hash of everything that
// produced it (its options and the keys of its inputs; lde/pipeline/store.hpp). So a killed run
// (kill -9 included) resumes where it stopped — training and adaptation even within the stage, from
// their checkpoints — a rerun recomputes nothing, and a changed option recomputes only what depends
// on it. Inside: the matrix of the paper's tables is planned into stages
// (src/experiment/matrix.cpp), each stage kind has one body (stages.cpp), an executor of
// lde/pipeline runs them, and the tables and the report are written from the results (tables.cpp,
// outputs.cpp).
//
// Outputs in OUT: tables.md (Tables I–V in the paper's layout), results.json (every run's test
// AP, curves, label quality, intervals), report.html (self-contained), figures/*.png.

#include <torch/torch.h>

#include <atomic>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "lde/experiment/config.hpp"
#include "lde/pipeline/plan.hpp"

namespace lde::experiment {

using pipeline::PlannedStage;

struct RunOptions {
  std::filesystem::path out;
  bool dry_run = false;  // print the plan only
  bool retrain = false;  // train the source detector and the CP model even where models/ has them
  std::filesystem::path
      models_dir;   // shipped models (manifest.json); empty: ../../models from the config
  int threads = 0;  // LibTorch threads (0: all cores)
  torch::Device device = torch::kCPU;
  double max_seconds = 0;  // stop (resumably) after this wall time; 0: none
  /// Local executor: stages at a time, each in a worker process (`lde experiment --only-stage`)
  /// with threads / jobs LibTorch threads (all for a stage that starts alone), started once its
  /// inputs are complete; its output goes
  /// to OUT/logs/<kind>-<key>.log. 1: one after the other in this process.
  int jobs = 1;
  bool show_progress = true;
  const std::atomic<bool>* stop = nullptr;  // set by SIGINT: stop at the next checkpoint

  /// Where stages run. local: one after the other in this process. slurm: each stage to run
  /// becomes an sbatch job (`lde experiment … --only-stage KIND/KEY`) depending (afterok) on the
  /// jobs of its inputs, plus a last job that writes the tables; the call returns once all are
  /// submitted. OUT must be a directory every node sees.
  enum class Executor { local, slurm } executor = Executor::local;
  struct Slurm {
    std::string sbatch = "sbatch";  // the command (a path, or a wrapper)
    std::vector<std::string> args;  // passed to every sbatch call (--partition, --time, ...)
    std::filesystem::path lde;      // the lde binary the jobs run (empty: this process's)
    std::string device;             // --device for the jobs (empty: cpu)
  } slurm;
  /// "KIND/KEY": run this one stage of the plan, whose inputs must be complete (a Slurm job's
  /// command); writes no tables.
  std::string only_stage;
  /// Called with the plan (each stage's state) before anything runs, also for dry_run.
  std::function<void(const std::vector<PlannedStage>&)> on_plan;
};

struct RunSummary {
  std::vector<PlannedStage> plan;
  std::vector<std::pair<std::string, std::string>>
      jobs;               // slurm: "kind/key" (or "report") → job id
  int ran = 0;            // stages computed by this call
  bool complete = false;  // every stage done and the outputs written from all of them
  std::string stopped;    // why it stopped early ("time box", "interrupted"), empty otherwise
  double seconds = 0;
  std::filesystem::path tables, results, report;
};

/// The plan as text: one line per stage (state, kind, name), then the counts and the estimate.
std::string format_plan(const std::vector<PlannedStage>& plan);

/// Runs (or with dry_run only plans) the experiment. The tables, results.json and report.html are
/// written from every finished run, also when the run stops early (cells not yet run show "…").
RunSummary run_experiment(const ExperimentConfig& config, const RunOptions& options);

}  // namespace lde::experiment
