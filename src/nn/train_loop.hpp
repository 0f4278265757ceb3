#pragma once
// The training loop shared by the single-agent trainer (train.cpp) and the CP trainer
// (cp_train.cpp), private to lde_nn: seeded epoch plans (sample order + one seed per position, so
// a resumed epoch replays the same batches), a loader thread preparing the next batch while the
// step runs, Adam step with gradient clipping, NaN/Inf guard, progress with loss and ETA,
// checkpoints every N steps and at every epoch end, and the stop conditions (signal, max steps,
// wall time) with a checkpoint.

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <future>
#include <memory>
#include <mutex>
#include <numeric>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <torch/torch.h>

#include "archive.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/distributed.hpp"
#include "lde/nn/pointpillars.hpp"
#include "lde/nn/train.hpp"

namespace lde::nn::detail {

inline std::string rng_to_string(const std::mt19937_64& rng) {
  std::ostringstream os;
  os << rng;
  return os.str();
}

inline void rng_from_string(std::mt19937_64& rng, const std::string& s, const std::filesystem::path& path) {
  std::istringstream is(s);
  is >> rng;
  if (is.fail()) throw DataError(path.string(), "train_state.rng_state", "unreadable RNG state");
}

/// The epoch's plan: the order of the samples and one seed per position (augmentation, keep
/// masks), both drawn from the trainer's RNG.
struct EpochPlan {
  std::vector<std::size_t> order;
  std::vector<std::uint64_t> seed;
};

inline EpochPlan plan_epoch(std::size_t n, std::mt19937_64& rng) {
  EpochPlan p;
  p.order.resize(n);
  std::iota(p.order.begin(), p.order.end(), std::size_t{0});
  for (std::size_t i = n; i > 1; --i) {
    std::uniform_int_distribution<std::size_t> d(0, i - 1);
    std::swap(p.order[i - 1], p.order[d(rng)]);
  }
  p.seed.resize(n);
  for (auto& s : p.seed) s = rng();
  return p;
}

/// Data parallel (o.distributed): the part of the epoch's plan this rank reads, DistributedSampler's
/// shard of the one seeded order every rank draws (a sample keeps its position's seed).
inline EpochPlan shard_plan(EpochPlan plan, const Distributed* dist) {
  if (!dist) return plan;
  EpochPlan shard;
  for (const auto q : shard_positions(plan.order.size(), dist->rank(), dist->world_size())) {
    shard.order.push_back(plan.order[q]);
    shard.seed.push_back(plan.seed[q]);
  }
  return shard;
}

/// Before the first step: a mid-epoch checkpoint continues only with the world size that wrote it;
/// every rank resumes at the same step, then takes rank 0's parameters.
inline void join_ranks(Distributed* dist, const std::vector<torch::Tensor>& parameters,
                       TrainState& state, const TrainRunOptions& o) {
  const std::int64_t world = dist ? dist->world_size() : 1;
  if (state.step_in_epoch > 0 && state.world_size != world) {
    throw UsageError(fmt::format("--resume: {} stopped mid-epoch with {} rank(s); resume it with the "
                                 "same world size, not {}",
                                 o.out.string(), state.world_size, world));
  }
  state.world_size = world;
  if (!dist) return;
  dist->check_same(state.step, "the step to resume at (--resume: the same checkpoint on every rank?)");
  dist->check_same(static_cast<std::int64_t>(std::hash<std::string>{}(state.rng_state)),
                   "the resumed RNG state (--resume: the same checkpoint on every rank?)");
  dist->broadcast(parameters);
}

inline void move_optimizer_state(torch::optim::Adam& opt, const torch::Device& device) {
  for (auto& kv : opt.state()) {
    auto& st = static_cast<torch::optim::AdamParamState&>(*kv.second);
    st.exp_avg(st.exp_avg().to(device));
    st.exp_avg_sq(st.exp_avg_sq().to(device));
    if (st.max_exp_avg_sq().defined()) st.max_exp_avg_sq(st.max_exp_avg_sq().to(device));
  }
}

/// The start every trainer shares: checks the run options, seeds LibTorch and the trainer's RNG
/// from the profile and, with `o.resume`, loads the checkpoint at `o.out` through `load`
/// (load_checkpoint or load_cp_checkpoint, which refuse another architecture), restoring the
/// training state and the RNG. Returns the loaded checkpoint when resuming.
template <class Load>
auto begin_run(const std::string& what, std::size_t samples, const DetectorConfig& config,
               const TrainRunOptions& o, TrainState& state, std::mt19937_64& rng, Load&& load)
    -> std::optional<decltype(load(o.out, &config))> {
  if (samples == 0) throw UsageError(what + ": no training samples");
  if (o.epochs < 1) throw UsageError(what + ": --epochs must be >= 1");
  if (o.out.empty()) throw UsageError(what + ": no output checkpoint path");
  torch::manual_seed(config.train.seed);
  rng.seed(config.train.seed);
  if (!o.resume) return std::nullopt;
  if (!std::filesystem::exists(o.out)) throw UsageError("--resume: no checkpoint at " + o.out.string());
  auto ck = load(o.out, &config);
  if (!ck.state) {
    throw DataError(o.out.string(), "train_state", "not a training checkpoint (no training state)");
  }
  state = *ck.state;
  if (!state.rng_state.empty()) rng_from_string(rng, state.rng_state, o.out);
  log().info("resuming {} at epoch {} step {} (last loss {:.4f})", o.out.string(), state.epoch,
             state.step, state.last_loss);
  return ck;
}

/// Restores the Adam state of the run being resumed (`o.out`) onto `o.device`, and its learning
/// rate: LibTorch's archive keeps the moments but not the rate, so the rate is in the TrainState —
/// `o.resume_lr` (--resume --lr: a step decay) replaces it. Sets state.lr to the rate in use.
inline void restore_optimizer(torch::optim::Adam& opt, const TrainRunOptions& o, TrainState& state) {
  archive::load_optimizer(o.out, opt);
  move_optimizer_state(opt, o.device);
  auto& first = static_cast<torch::optim::AdamOptions&>(opt.param_groups().at(0).options());
  double lr = first.lr();
  if (o.resume_lr) {
    lr = *o.resume_lr;
    log().info("resumed at lr {:g} (--lr; the run had {:g})", lr, state.lr);
  } else if (state.lr > 0) {
    lr = state.lr;
    log().info("resumed at the run's lr {:g}", lr);
  } else {
    log().warn("{} predates the stored learning rate; continuing at the profile's lr {:g}",
               o.out.string(), lr);
  }
  for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
  state.lr = lr;
}

/// The thread that prepares the batches, one for the whole run, running what it is given in
/// order. With a fresh thread per batch (std::async, before), the first parallel ATen operator
/// on each new thread re-initialised LibTorch's thread settings (at::init_num_threads →
/// at::set_num_threads, which destroys and re-creates LibTorch's pthreadpool) and started a new
/// OpenMP team for it: `lde train --profile quick` took 30 % more CPU and made 7 % fewer steps/s.
template <class Batch>
class BatchLoader {
 public:
  BatchLoader() : thread_([this] { run(); }) {}
  BatchLoader(const BatchLoader&) = delete;
  BatchLoader& operator=(const BatchLoader&) = delete;
  /// Runs what is still queued, then stops.
  ~BatchLoader() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
    }
    wake_.notify_one();
    thread_.join();
  }

  /// `prepare` runs on the loader thread after everything submitted before it; its result (or
  /// exception) arrives through the future.
  std::future<Batch> submit(std::function<Batch()> prepare) {
    std::packaged_task<Batch()> task(std::move(prepare));
    auto result = task.get_future();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      queue_.push_back(std::move(task));
    }
    wake_.notify_one();
    return result;
  }

 private:
  void run() {
    for (;;) {
      std::packaged_task<Batch()> task;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [this] { return done_ || !queue_.empty(); });
        if (queue_.empty()) return;
        task = std::move(queue_.front());
        queue_.pop_front();
      }
      task();
    }
  }

  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::packaged_task<Batch()>> queue_;
  bool done_ = false;
  std::thread thread_;  // last: it starts once the members above exist
};

/// What differs between the trainers.
template <class Batch>
struct LoopSpec {
  std::string what;      // "training", "CP training": messages
  std::string progress;  // progress label, e.g. "train quick"
  std::size_t samples = 0, batch_size = 1;
  /// Builds batch `step` of the epoch (samples plan.order[step·bs ...]); runs on the loader thread.
  std::function<Batch(std::int64_t step, const EpochPlan& plan)> prepare;
  /// Forward pass and loss of a batch (on the training thread).
  std::function<LossBreakdown(Batch& batch)> loss;
  /// Writes the checkpoint (model, optimizer, `state`).
  std::function<void(const TrainState& state)> save;
  /// Optional: per-batch statistics, and the note appended to the epoch's log line (which then
  /// resets them).
  std::function<void(const Batch& batch)> on_batch;
  std::function<std::string()> epoch_note;
};

/// Runs epochs state.epoch … o.epochs−1 from state.step_in_epoch; `rng` is the trainer's RNG
/// positioned at the start of state.epoch. Returns the result; throws Error on divergence (the
/// last checkpoint is kept).
template <class Batch>
TrainResult run_loop(const LoopSpec<Batch>& spec, torch::optim::Adam& optimizer,
                     const std::vector<torch::Tensor>& parameters, const TrainOptions& tc,
                     const TrainRunOptions& o, TrainState state, std::mt19937_64& rng,
                     std::chrono::steady_clock::time_point t_start, torch::nn::Module* model) {
  const std::size_t n = spec.samples, bs = spec.batch_size;
  if (state.lr <= 0) state.lr = tc.lr;  // a fresh run (a resumed one was set by restore_optimizer)
  const std::size_t n_rank = o.distributed ? shard_positions(n, 0, o.distributed->world_size()).size() : n;
  const auto steps_per_epoch = static_cast<std::int64_t>((n_rank + bs - 1) / bs);
  const std::int64_t total_steps = steps_per_epoch * o.epochs;
  TrainResult result;
  auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  };
  // Progress and ETA against the limit that binds: the epochs, max_steps or the time box.
  const std::int64_t last_step = o.max_steps > 0 ? std::min(o.max_steps, total_steps) : total_steps;
  ProgressOptions progress_options{o.show_progress ? ProgressOptions::Mode::automatic
                                                   : ProgressOptions::Mode::silent};
  if (o.max_seconds > 0) progress_options.time_limit_s = std::max(1e-3, o.max_seconds - elapsed());
  Progress progress(spec.progress,
                    static_cast<std::size_t>(std::max<std::int64_t>(0, last_step - state.step)),
                    progress_options);
  auto local_stop_reason = [&] {
    if (o.stop && o.stop->load()) return StopReason::stop_requested;
    if (o.max_steps > 0 && state.step >= o.max_steps) return StopReason::max_steps;
    if (o.max_seconds > 0 && elapsed() >= o.max_seconds) return StopReason::time_box;
    return StopReason::completed;
  };
  // Data parallel: every rank stops after the same step (a rank stopped by another one's limit
  // reports it as a stop request).
  auto stop_reason = [&] {
    const StopReason why = local_stop_reason();
    if (!o.distributed) return why;
    const bool any = o.distributed->any(why != StopReason::completed);
    return any && why == StopReason::completed ? StopReason::stop_requested : why;
  };
  auto save = [&](const TrainState& s) {
    if (!o.distributed || o.distributed->is_main()) spec.save(s);
  };
  auto diverged = [&](const std::string& what_is, double v, std::future<Batch>& next) {
    if (next.valid()) next.wait();
    return Error(spec.what + " diverged: " + what_is + " is " + std::to_string(v) + " at step " +
                 std::to_string(state.step + 1) + "; the last good checkpoint is kept at " +
                 o.out.string());
  };

  join_ranks(o.distributed, parameters, state, o);
  if (o.max_steps > 0 && state.step >= o.max_steps) {
    // --resume of a run that already reached --max-steps: not one step more.
    progress.finish();
    result.interrupted = state.epoch < o.epochs;
    result.stop = result.interrupted ? StopReason::max_steps : StopReason::completed;
    result.state = state;
    result.seconds = elapsed();
    return result;
  }
  // SyncBN: the training forwards of this thread normalise over all ranks' batches.
  std::optional<SyncBatchNormScope> sync_bn;
  if (o.distributed && o.sync_batchnorm) sync_bn.emplace(*o.distributed);
  BatchLoader<Batch> loader;
  for (std::int64_t epoch = state.epoch; epoch < o.epochs; ++epoch) {
    if (o.on_epoch_begin) o.on_epoch_begin(EpochEvent{epoch, state.step, state.step_in_epoch, model});
    const std::string epoch_rng = rng_to_string(rng);
    // Shared with the loader's tasks: one still queued when an exception leaves this epoch runs
    // before the loader stops, after the epoch's locals are gone.
    const auto plan =
        std::make_shared<const EpochPlan>(shard_plan(plan_epoch(n, rng), o.distributed));
    const std::int64_t first = state.step_in_epoch;
    auto prepare = [&spec, &plan, &loader](std::int64_t s) {
      return loader.submit([&spec, plan, s] { return spec.prepare(s, *plan); });
    };

    double epoch_loss = 0;
    std::int64_t epoch_steps = 0;
    std::future<Batch> next;
    if (first < steps_per_epoch) next = prepare(first);
    for (std::int64_t s = first; s < steps_per_epoch; ++s) {
      Batch batch = next.get();
      // The loader prepares the next batch while this step runs.
      if (s + 1 < steps_per_epoch) next = prepare(s + 1);
      if (spec.on_batch) spec.on_batch(batch);

      optimizer.zero_grad();
      LossBreakdown loss = spec.loss(batch);
      double loss_v = loss.total.item<double>();
      if (!o.distributed && !std::isfinite(loss_v)) throw diverged("loss", loss_v, next);
      loss.total.backward();
      if (o.distributed) {
        // Data parallel: the mean gradient (and loss) of all ranks' batches; NaN on one is NaN on all.
        loss_v = o.distributed->average_gradients(parameters, loss_v);
        if (!std::isfinite(loss_v)) throw diverged("loss", loss_v, next);
      }
      if (tc.grad_clip_norm > 0) {
        const double norm = torch::nn::utils::clip_grad_norm_(parameters, tc.grad_clip_norm);
        if (!std::isfinite(norm)) throw diverged("gradient norm", norm, next);
      }
      optimizer.step();

      ++state.step;
      state.step_in_epoch = s + 1;
      state.last_loss = loss_v;
      state.rng_state = epoch_rng;  // a mid-epoch checkpoint replays this epoch's plan
      result.losses.push_back(loss_v);
      epoch_loss += loss_v;
      ++epoch_steps;
      StepReport rep{epoch, state.step, loss_v, loss.cls.item<double>(), loss.box.item<double>(),
                     loss.dir.item<double>(), loss.num_positive,
                     static_cast<torch::optim::AdamOptions&>(optimizer.param_groups().at(0).options()).lr()};
      if (o.on_step) o.on_step(rep);
      progress.set_status(fmt::format("epoch {}/{} loss {:.4f} (cls {:.3f} box {:.3f} dir {:.3f})",
                                      epoch + 1, o.epochs, loss_v, rep.cls, rep.box, rep.dir));
      progress.advance();

      const StopReason why = stop_reason();
      const bool stop_now = why != StopReason::completed;
      if (stop_now && s + 1 < steps_per_epoch) {
        if (next.valid()) next.wait();
        save(state);
        result.interrupted = true;
        result.stop = why;
        result.state = state;
        progress.finish();
        // The caller's closing line says this (describe_stop); here for --log-level debug.
        log().debug("{} {}; checkpoint {}", spec.what, describe_stop(result, o), o.out.string());
        result.seconds = elapsed();
        return result;
      }
      if (state.step % tc.checkpoint_every_steps == 0 && s + 1 < steps_per_epoch) save(state);
      if (stop_now) break;  // last step of the epoch: the epoch checkpoint below is the stop point
    }
    if (o.on_epoch_end) o.on_epoch_end(EpochEvent{epoch, state.step, state.step_in_epoch, model});
    state.epoch = epoch + 1;
    state.step_in_epoch = 0;
    state.rng_state = rng_to_string(rng);
    save(state);
    log().info("{} epoch {}/{}: mean loss {:.4f} over {} steps{}", spec.what, epoch + 1, o.epochs,
               epoch_steps ? epoch_loss / static_cast<double>(epoch_steps) : 0.0, epoch_steps,
               spec.epoch_note ? spec.epoch_note() : std::string());
    if (const StopReason why = stop_reason(); why != StopReason::completed) {
      result.interrupted = state.epoch < o.epochs;
      if (result.interrupted) result.stop = why;
      break;
    }
  }
  progress.finish();
  result.state = state;
  result.seconds = elapsed();
  return result;
}

}  // namespace lde::nn::detail
