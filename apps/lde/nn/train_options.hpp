#pragma once
// What `lde train` and `lde train-cp` share: the options of a training run, how they change the
// profile, the run options, Ctrl-C (save and exit 130) and the closing line.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "../data_args.hpp"
#include "../interrupt.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/distributed.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/train.hpp"

namespace lde::cli::train {

struct Args : DataArgs {
  Args() { split = "train"; }
  std::string profile = "quick";
  int epochs = 0;
  std::string out;
  int threads = 0;
  std::string device = "cpu";
  bool resume = false;
  bool no_augment = false;
  std::optional<unsigned long long> seed;
  std::optional<int> batch_size;
  std::optional<double> lr;
  std::int64_t max_steps = 0;
  double max_minutes = 0;
  int min_points = 1;
  // Data parallel (docs/distributed.md); without these, torchrun's environment (lde launch sets it).
  std::string dist_url;
  std::optional<int> world_size, rank;
  double dist_timeout_s = nn::DistributedOptions{}.timeout_s;
  bool local_bn = false;
};

/// The options every trainer has; `what` names the checkpoint in the help ("Checkpoint", ...).
inline void add_options(CLI::App& app, Args& a, const std::string& data_help, const std::string& what) {
  DataHelp help;
  help.data = data_help;
  help.split = "Training split";
  help.limit = "Use only the first N frames of the split (0: all)";
  add_data_options(app, a, help);
  app.add_option("--profile", a.profile, "Detector profile: tiny, quick, paper, or a .yaml file")
      ->capture_default_str();
  app.add_option("--epochs", a.epochs, "Total epochs (a resumed run counts the earlier ones)")
      ->required()
      ->check(CLI::PositiveNumber);
  app.add_option("--out", a.out, what + " to write (atomically, during and after training)")->required();
  app.add_option("--threads", a.threads,
                 "LibTorch and pillarization threads per rank (0: the hardware threads, shared out "
                 "among the ranks on this machine)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--device", a.device, "cpu, cuda, cuda:N")->capture_default_str();
  app.add_flag("--resume", a.resume, "Continue from the checkpoint at --out");
  app.add_flag("--no-augment", a.no_augment, "Switch off flip/rotation/scaling augmentation");
  app.add_option("--seed", a.seed, "Override the profile's train.seed");
  app.add_option("--batch-size", a.batch_size, "Override the profile's train.batch_size (frames)");
  app.add_option("--lr", a.lr,
                 "Override the profile's train.lr; with --resume, replaces the stored rate "
                 "(a step decay)")
      ->check(CLI::PositiveNumber);
  app.add_option("--max-steps", a.max_steps, "Stop (with a checkpoint) after this global step (0: none)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--max-minutes", a.max_minutes,
                 "Stop (with a checkpoint) after this wall time; --resume continues (0: none)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--dist-url", a.dist_url,
                 "Data parallel: rank 0's rendezvous tcp://HOST:PORT (else MASTER_ADDR/MASTER_PORT)");
  app.add_option("--world-size", a.world_size, "Data parallel: ranks in all (else WORLD_SIZE)")
      ->check(CLI::PositiveNumber);
  app.add_option("--rank", a.rank, "Data parallel: this process's rank (else RANK)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--dist-timeout", a.dist_timeout_s,
                 "Data parallel: seconds the rendezvous and every collective wait for the other ranks")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_flag("--local-bn", a.local_bn,
               "Data parallel: BatchNorm statistics of each rank's own batch (default: of all ranks' "
               "batches together, SyncBN, as one process with the whole batch)");
}

/// --threads, where 0 shares the hardware threads out among the ranks on this machine
/// (LOCAL_WORLD_SIZE, set by lde launch and torchrun), as torchrun's OMP_NUM_THREADS=1 avoids
/// oversubscription.
inline int threads(const Args& a) {
  if (a.threads > 0) return a.threads;
  const char* local = std::getenv("LOCAL_WORLD_SIZE");
  const int ranks = local ? std::max(1, std::atoi(local)) : 1;
  const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return ranks > 1 ? std::max(1, hw / ranks) : a.threads;
}

/// Joins the process group when this is a data-parallel run: --dist-url/--world-size/--rank, else
/// torchrun's environment. Null for one process (no flags, no WORLD_SIZE, or a world of 1).
inline std::unique_ptr<nn::Distributed> join(const Args& a) {
  std::optional<nn::DistributedOptions> d;
  if (!a.dist_url.empty() || a.world_size || a.rank) {
    if (a.dist_url.empty() || !a.world_size || !a.rank) {
      throw UsageError("--dist-url, --world-size and --rank go together");
    }
    d.emplace();
    nn::parse_dist_url(a.dist_url, *d);
    d->world_size = *a.world_size;
    d->rank = *a.rank;
    if (const char* local = std::getenv("LOCAL_RANK")) d->local_rank = std::max(0, std::atoi(local));
    if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME")) d->interface = ifname;
  } else {
    d = nn::distributed_from_env();
  }
  if (!d || d->world_size == 1) return nullptr;
  d->timeout_s = a.dist_timeout_s;
  nn::validate(*d);
  return std::make_unique<nn::Distributed>(*d);
}

/// The profile with the command's overrides, validated.
inline nn::DetectorConfig config(const Args& a) {
  nn::DetectorConfig c = nn::load_profile(a.profile);
  if (a.no_augment) c.train.augment.enabled = false;
  if (a.seed) c.train.seed = *a.seed;
  if (a.batch_size) c.train.batch_size = *a.batch_size;
  if (a.lr) c.train.lr = *a.lr;
  c.pillar.threads = threads(a);
  nn::validate(c, "--profile " + a.profile + " with flags");
  return c;
}

inline nn::TrainRunOptions run_options(const Args& a, const torch::Device& device) {
  nn::TrainRunOptions run;
  run.epochs = a.epochs;
  run.out = a.out;
  run.resume = a.resume;
  run.device = device;
  run.max_steps = a.max_steps;
  run.max_seconds = a.max_minutes * 60.0;
  if (a.resume) run.resume_lr = a.lr;
  run.sync_batchnorm = !a.local_bn;
  return run;
}

/// Runs `train(run)` with Ctrl-C setting run.stop (the loop then saves and returns), writes the
/// config beside the checkpoint, prints the closing line; the exit code (130 after Ctrl-C).
template <class Train>
int run(const Args& a, const nn::DetectorConfig& config, nn::TrainRunOptions run, const char* what,
        Train&& train) {
  // Data parallel: rank 0 alone shows progress, logs at info, writes the checkpoint and its config.
  const std::unique_ptr<nn::Distributed> dist = join(a);
  const bool main_rank = !dist || dist->is_main();
  if (dist) {
    run.distributed = dist.get();
    run.show_progress = run.show_progress && main_rank;
    if (!main_rank && lde::log().level() < spdlog::level::warn) lde::log().set_level(spdlog::level::warn);
  }
  nn::TrainResult result;
  {
    const StopOnSigint sigint;
    run.stop = sigint.flag();
    result = train(run);
  }
  if (dist) {
    const auto& st = dist->gradient_stats();
    if (st.calls > 0) {
      const auto steps = static_cast<double>(st.calls);
      const auto& bn = dist->batchnorm_stats();
      lde::log().info("data parallel, {} ranks: gradient all-reduce {:.2f} ms and {:.2f} MB per step; "
                      "BatchNorm {} ({} all-reduces, {:.2f} ms and {:.1f} kB per step)",
                      dist->world_size(), 1e3 * st.seconds / steps,
                      static_cast<double>(st.bytes) / steps / 1e6,
                      run.sync_batchnorm ? "synchronised" : "local", bn.calls / st.calls,
                      1e3 * bn.seconds / steps, static_cast<double>(bn.bytes) / steps / 1e3);
    }
  }
  if (!main_rank) return result.interrupted && StopOnSigint::requested() ? 130 : 0;
  // The config that produced the checkpoint, beside it (it is inside the checkpoint too).
  io::write_file_atomic(a.out + ".yaml", nn::to_yaml(config));
  // The closing line: where and why it stopped, where the checkpoint went, how to go on.
  const char* next = "";
  if (result.stop == nn::StopReason::time_box || result.stop == nn::StopReason::stop_requested) {
    next = "; to continue, run the same command with --resume";
  } else if (result.stop == nn::StopReason::max_steps) {
    next = "; to continue, --resume with a larger --max-steps";
  }
  std::printf("%s (last loss %.4f, %s); %s %s%s\n", nn::describe_stop(result, run).c_str(),
              result.state.last_loss, format_duration(result.seconds).c_str(), what, a.out.c_str(),
              next);
  return result.interrupted && StopOnSigint::requested() ? 130 : 0;
}

}  // namespace lde::cli::train
