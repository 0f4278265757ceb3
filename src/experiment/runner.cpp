// The experiment runner (include/lde/experiment/runner.hpp): plans the paper's matrix
// (matrix.cpp) into stages (stages.cpp), runs them with one of the pipeline's executors and writes
// the tables and the report (tables.cpp, outputs.cpp).
#include "lde/experiment/runner.hpp"

#include <fmt/format.h>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/pipeline/executor.hpp"
#include "matrix.hpp"
#include "outputs.hpp"

namespace lde::experiment {

namespace fs = std::filesystem;

std::string format_plan(const std::vector<PlannedStage>& plan) {
  return pipeline::format_plan(plan);
}

namespace {

/// `lde experiment` with this run's config, store and options, for a worker or a Slurm job.
std::vector<std::string> worker_command(const ExperimentConfig& c, const RunOptions& o,
                                        int threads) {
  const fs::path lde = o.slurm.lde.empty() ? fs::read_symlink("/proc/self/exe") : o.slurm.lde;
  std::vector<std::string> argv = {lde.string(), "experiment",
                                   "--config",   fs::absolute(c.file).string(),
                                   "--out",      fs::absolute(o.out).string(),
                                   "--threads",  std::to_string(threads)};
  if (!o.models_dir.empty())
    argv.insert(argv.end(), {"--models", fs::absolute(o.models_dir).string()});
  if (o.retrain) argv.push_back("--retrain");
  if (!o.slurm.device.empty()) argv.insert(argv.end(), {"--device", o.slurm.device});
  return argv;
}

std::unique_ptr<pipeline::Executor> make_executor(const ExperimentConfig& c, const RunOptions& o) {
  if (o.executor == RunOptions::Executor::slurm) {
    pipeline::SlurmExecutor::Options so;
    so.sbatch = o.slurm.sbatch;
    so.args = o.slurm.args;
    so.command = worker_command(c, o, o.threads);
    so.dir = fs::absolute(o.out) / "slurm";
    so.name = c.name;
    return std::make_unique<pipeline::SlurmExecutor>(std::move(so));
  }
  if (o.jobs > 1) {
    auto launch = [&c, &o](const pipeline::Stage& s, int threads, double minutes_left,
                           const fs::path& log) {
      std::vector<std::string> argv = worker_command(c, o, threads);
      argv.insert(argv.end(), {"--only-stage", s.kind + "/" + s.key});
      if (minutes_left > 0)
        argv.insert(argv.end(), {"--max-minutes", fmt::format("{}", minutes_left)});
      return pipeline::spawn_process(argv, log);
    };
    return std::make_unique<pipeline::ParallelExecutor>(o.jobs, o.threads,
                                                        fs::absolute(o.out) / "logs", launch);
  }
  return std::make_unique<pipeline::SequentialExecutor>();
}

}  // namespace

RunSummary run_experiment(const ExperimentConfig& config, const RunOptions& options) {
  if (options.out.empty()) throw UsageError("lde experiment: no output directory (--out)");
  Workspace ws(config, options);
  const Matrix matrix = plan_matrix(ws);
  RunSummary summary;
  summary.plan = ws.plan.states(ws.store);
  if (!options.only_stage.empty()) {
    const pipeline::ExecuteResult r = pipeline::execute_one(ws.plan, ws.store, options.only_stage);
    summary.ran = r.ran;
    summary.stopped = r.stopped;
    summary.complete = r.stopped.empty();
    summary.seconds = ws.elapsed();
    return summary;
  }
  if (options.on_plan) options.on_plan(summary.plan);
  if (options.dry_run) return summary;
  fs::create_directories(ws.store.root());
  pipeline::ExecuteOptions eo;
  eo.max_seconds = options.max_seconds;
  eo.t0 = ws.t0();
  eo.stop = options.stop;
  const pipeline::ExecuteResult r = make_executor(config, options)->execute(ws.plan, ws.store, eo);
  summary.ran = r.ran;
  summary.stopped = r.stopped;
  summary.jobs = r.jobs;
  summary.seconds = ws.elapsed();
  // Slurm: the last job writes the outputs, once every stage is done.
  if (options.executor != RunOptions::Executor::slurm)
    write_outputs(ws, matrix, r.stopped.empty(), summary);
  return summary;
}

}  // namespace lde::experiment
