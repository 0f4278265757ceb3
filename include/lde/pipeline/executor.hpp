#pragma once
// Executors run a plan against a store (docs/experiments.md#executors): one after the other in
// this process, in worker processes up to N at a time, or as Slurm jobs. Each runs a stage only
// once the stages it depends on are complete, records it complete in the store, and stops
// resumably at the time box or on Ctrl-C. Torch-free.

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "lde/pipeline/plan.hpp"
#include "lde/pipeline/store.hpp"

namespace lde::pipeline {

struct ExecuteOptions {
  double max_seconds = 0;  // stop (resumably) after this wall time; 0: none
  std::chrono::steady_clock::time_point t0 =
      std::chrono::steady_clock::now();     // the time box's start
  const std::atomic<bool>* stop = nullptr;  // set by SIGINT: stop at the next checkpoint
};

struct ExecuteResult {
  int ran = 0;          // stages computed
  std::string stopped;  // why it stopped early ("time box", "interrupted"), empty otherwise
  std::vector<std::pair<std::string, std::string>>
      jobs;  // slurm: "kind/key" (or "report") → job id
};

class Executor {
 public:
  virtual ~Executor() = default;
  /// Runs every stage of `plan` not yet complete in `store`. Throws lde::Error when a stage fails.
  virtual ExecuteResult execute(const Plan& plan, Store& store, const ExecuteOptions& options) = 0;
};

/// Runs stage `i` into its store directory and records it complete (Stopped propagates).
void run_stage(const Plan& plan, int i, Store& store);

/// One after the other in this process, in plan order (every stage comes after its inputs).
class SequentialExecutor final : public Executor {
 public:
  ExecuteResult execute(const Plan& plan, Store& store, const ExecuteOptions& options) override;
};

/// Up to `jobs` stages at a time, each in a worker process started by `launch` once its inputs are
/// complete, the head of the longest estimated chain first; a stage that starts alone gets every
/// thread. A worker exits 0 when its stage is complete, 75 when it stopped at the time box, 130 on
/// Ctrl-C; anything else fails the run (after the running workers finish).
class ParallelExecutor final : public Executor {
 public:
  /// `threads`: of the machine (0: all, the worker decides), shared by the `jobs` workers.
  /// Starts the worker of stage `i` with `threads` threads and `minutes_left` of the time box (0:
  /// none), its output into `log`; returns its pid.
  using Launch = std::function<pid_t(const Stage& stage, int threads, double minutes_left,
                                     const std::filesystem::path& log)>;
  ParallelExecutor(int jobs, int threads, std::filesystem::path logs, Launch launch);
  ExecuteResult execute(const Plan& plan, Store& store, const ExecuteOptions& options) override;

 private:
  int jobs_, threads_;
  std::filesystem::path logs_;
  Launch launch_;
};

/// Each stage to run becomes an sbatch job (`command` + `--only-stage KIND/KEY`) depending
/// (afterok) on the jobs of its inputs, plus a last job running `command` alone (the tables);
/// returns once all are submitted, writing DIR/jobs.json.
class SlurmExecutor final : public Executor {
 public:
  struct Options {
    std::string sbatch = "sbatch";     // the command (a path, or a wrapper)
    std::vector<std::string> args;     // passed to every sbatch call (--partition, ...)
    std::vector<std::string> command;  // the worker command (argv) without --only-stage
    std::filesystem::path dir;         // scripts, logs and jobs.json
    std::string name;                  // the experiment (job names and comments)
  };
  explicit SlurmExecutor(Options options) : o_(std::move(options)) {}
  ExecuteResult execute(const Plan& plan, Store& store, const ExecuteOptions& options) override;

 private:
  Options o_;
};

/// Runs the one stage "KIND/KEY" of the plan, whose inputs must be complete (UsageError
/// otherwise); a complete stage is not run again. A worker's or a Slurm job's body.
ExecuteResult execute_one(const Plan& plan, Store& store, const std::string& id);

/// Starts `argv` as a child process with stdout and stderr into `log` (truncated); its pid. The
/// child is killed when this process dies (kill -9 included), so a rerun never finds a worker of
/// the previous run still writing a stage.
pid_t spawn_process(const std::vector<std::string>& argv, const std::filesystem::path& log);

}  // namespace lde::pipeline
