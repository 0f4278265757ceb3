// lde experiment: the paper's tables on the simulator in one command (docs/experiments.md). Prints
// the plan (stages, how many are cached, an estimate), runs what is not cached with progress, and
// writes OUT/tables.md, OUT/results.json and OUT/report.html. Killed or stopped, the same command
// continues where it stopped; --max-minutes stops it resumably.
#include <cstdio>

#include "../command.hpp"
#include "../interrupt.hpp"
#include "lde/experiment/config.hpp"
#include "lde/experiment/runner.hpp"
#include "lde/nn/tensor.hpp"
#include "train_options.hpp"

namespace {

struct ExperimentArgs {
  std::string config;
  std::string out;
  bool dry_run = false;
  bool retrain = false;
  std::string models;
  int threads = 0;
  std::string device = "cpu";
  double max_minutes = 0;
  std::string executor = "local";
  std::string sbatch = "sbatch";
  std::vector<std::string> sbatch_args;
  std::string only_stage;
  int jobs = 1;
};

int run(const ExperimentArgs& a) {
  using namespace lde;
  const experiment::ExperimentConfig config = experiment::load_experiment_config(a.config);
  experiment::RunOptions o;
  o.out = a.out;
  o.dry_run = a.dry_run;
  o.retrain = a.retrain;
  o.models_dir = a.models;
  o.threads = nn::set_torch_threads(a.threads);
  o.device = nn::parse_device(a.device);
  o.max_seconds = a.max_minutes * 60;
  o.executor = a.executor == "slurm" ? experiment::RunOptions::Executor::slurm
                                     : experiment::RunOptions::Executor::local;
  o.slurm.sbatch = a.sbatch;
  o.slurm.args = a.sbatch_args;
  if (a.device != "cpu") o.slurm.device = a.device;
  o.only_stage = a.only_stage;
  o.jobs = a.jobs;
  o.on_plan = [&](const std::vector<experiment::PlannedStage>& plan) {
    const std::string workers = o.jobs > 1 && o.executor == experiment::RunOptions::Executor::local
                                    ? fmt::format(" ({} worker processes)", o.jobs)
                                    : "";
    std::printf("lde experiment %s: plan%s\n%s", config.name.c_str(), workers.c_str(),
                experiment::format_plan(plan).c_str());
    std::fflush(stdout);
  };
  experiment::RunSummary s;
  {
    const cli::StopOnSigint sigint;
    o.stop = sigint.flag();
    s = experiment::run_experiment(config, o);
  }
  if (a.dry_run) return 0;
  if (!a.only_stage.empty()) {
    if (!s.stopped.empty()) {
      std::printf("stage %s stopped (%s); run the same command again to continue it\n",
                  a.only_stage.c_str(), s.stopped.c_str());
      return cli::StopOnSigint::requested() ? 130 : 75;  // EX_TEMPFAIL: not done, resumable
    }
    std::printf("stage %s complete (%d run)\n", a.only_stage.c_str(), s.ran);
    return 0;
  }
  if (o.executor == experiment::RunOptions::Executor::slurm) {
    std::printf(
        "experiment %s: %zu Slurm jobs submitted (the last, %s, writes the tables into %s); jobs "
        "and logs in "
        "%s/slurm/ (jobs.json); watch with `squeue`. Submitting again resubmits only what is not "
        "complete.\n",
        config.name.c_str(), s.jobs.size(), s.jobs.empty() ? "-" : s.jobs.back().second.c_str(),
        a.out.c_str(), a.out.c_str());
    return 0;
  }
  if (!s.tables.empty()) {
    // Table I on the terminal: the first table of tables.md.
    std::FILE* f = std::fopen(s.tables.c_str(), "r");
    if (f) {
      char line[4096];
      bool in_table = false;
      while (std::fgets(line, sizeof line, f)) {
        const std::string l = line;
        if (l.rfind("### Table I:", 0) == 0)
          in_table = true;
        else if (l.rfind("### Table", 0) == 0 && in_table)
          break;
        if (in_table) std::fputs(line, stdout);
      }
      std::fclose(f);
    }
  }
  if (!s.stopped.empty()) {
    std::printf(
        "experiment %s stopped (%s) after %d stages in %.0f s; to continue, run the same command "
        "again. "
        "Partial tables: %s, report %s\n",
        config.name.c_str(), s.stopped.c_str(), s.ran, s.seconds, s.tables.c_str(),
        s.report.c_str());
    return cli::StopOnSigint::requested() ? 130 : 0;
  }
  std::printf("experiment %s done: %d stages run, %.0f s; tables %s, results %s, report %s\n",
              config.name.c_str(), s.ran, s.seconds, s.tables.c_str(), s.results.c_str(),
              s.report.c_str());
  return 0;
}

lde::cli::Register reg{
    "experiment",
    "Regenerate the paper's tables on the simulator (content-addressed, resumable stages)",
    [](CLI::App& app) {
      auto a = std::make_shared<ExperimentArgs>();
      app.add_option("--config", a->config, "Experiment file (configs/experiments/*.yaml)")
          ->required();
      app.add_option("--out", a->out,
                     "Output directory (store/, tables.md, results.json, report.html)")
          ->required();
      app.add_flag("--dry-run", a->dry_run, "Print the plan (stages, cached, estimate) and stop");
      app.add_flag("--retrain", a->retrain,
                   "Train the source detector and the CP model even where models/ ships them");
      app.add_option(
          "--models", a->models,
          "Directory of shipped models with manifest.json (default: ../../models from the config)");
      app.add_option("--threads", a->threads, "LibTorch threads (0: all cores)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--device", a->device, "cpu, cuda, cuda:N")->capture_default_str();
      app.add_option("--max-minutes", a->max_minutes,
                     "Stop resumably after this wall time (0: none)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--executor", a->executor,
                     "local: run the stages here, one after the other; slurm: submit each stage as "
                     "an sbatch job "
                     "depending on its inputs' jobs, and a last job for the tables (OUT on a "
                     "shared file system)")
          ->capture_default_str()
          ->check(CLI::IsMember({"local", "slurm"}));
      app.add_option("--jobs", a->jobs,
                     "Local executor: run up to N stages at a time in worker processes, each with "
                     "threads/N LibTorch threads, as soon as their inputs are complete (1: one by "
                     "one here)")
          ->capture_default_str()
          ->check(CLI::PositiveNumber);
      app.add_option("--sbatch", a->sbatch, "The sbatch command (--executor slurm)")
          ->capture_default_str();
      app.add_option(
          "--sbatch-arg", a->sbatch_args,
          "An argument for every sbatch call, repeatable (e.g. --sbatch-arg=--partition=cpu "
          "--sbatch-arg=--cpus-per-task=4 with --threads 4)");
      app.add_option(
          "--only-stage", a->only_stage,
          "Run the one stage KIND/KEY of the plan (its inputs complete); what a Slurm job runs");
      return [a] { return run(*a); };
    }};

}  // namespace
