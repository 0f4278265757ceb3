#include "lde/nn/train.hpp"

#include <chrono>
#include <cmath>
#include <future>
#include <numeric>
#include <sstream>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"

namespace lde::nn {

// ---------------------------------------------------------------------------------------------
// Samples

DatasetSamples::DatasetSamples(const core::Dataset& dataset, const std::string& split,
                               std::size_t limit, eval::GroundTruthOptions gt)
    : dataset_(dataset), indices_(dataset.split(split)), gt_(gt) {
  eval::validate(gt_);
  if (limit > 0 && indices_.size() > limit) indices_.resize(limit);
  cache_.resize(indices_.size());
}

TrainSample DatasetSamples::sample(std::size_t i) const {
  std::lock_guard<std::mutex> lock(mutex_);
  if (i >= indices_.size()) throw UsageError("DatasetSamples: sample index out of range");
  if (!cache_[i]) {
    const core::Frame frame = dataset_.frame(indices_[i]);
    auto s = std::make_shared<TrainSample>();
    s->cloud = frame.learner().cloud;
    s->boxes = eval::learner_ground_truth(frame, gt_);
    s->key = frame.sequence + "/" + std::to_string(frame.index);
    cache_[i] = std::move(s);
  }
  return *cache_[i];
}

// ---------------------------------------------------------------------------------------------
// Augmentation (OpenPCDet order: flip, rotation, scaling)

void augment(TrainSample& s, const AugmentOptions& o, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const bool flip = o.flip_y && u01(rng) < 0.5;
  const double rot = o.rotation_rad > 0 ? (2 * u01(rng) - 1) * o.rotation_rad : 0.0;
  const double scale = o.scale_min + (o.scale_max - o.scale_min) * u01(rng);
  const double c = std::cos(rot), sn = std::sin(rot);
  float* p = s.cloud.data();
  for (std::size_t i = 0; i < s.cloud.size(); ++i, p += 4) {
    double x = p[0], y = flip ? -p[1] : p[1];
    p[0] = static_cast<float>((c * x - sn * y) * scale);
    p[1] = static_cast<float>((sn * x + c * y) * scale);
    p[2] = static_cast<float>(p[2] * scale);
  }
  auto apply = [&](std::vector<core::Box3D>& boxes) {
    for (auto& b : boxes) {
      double x = b.x, y = flip ? -b.y : b.y, yaw = flip ? -b.yaw : b.yaw;
      b.x = (c * x - sn * y) * scale;
      b.y = (sn * x + c * y) * scale;
      b.z *= scale;
      b.l *= scale;
      b.w *= scale;
      b.h *= scale;
      b.yaw = core::normalize_angle(yaw + rot);
    }
  };
  apply(s.boxes);
  apply(s.ignored);
}

// ---------------------------------------------------------------------------------------------
// Training

namespace {

struct PreparedBatch {
  PillarBatch pillars;
  BatchTargets targets;
  std::int64_t pillars_dropped = 0;
  std::int64_t points_dropped = 0;
};

std::string rng_to_string(const std::mt19937_64& rng) {
  std::ostringstream os;
  os << rng;
  return os.str();
}

void rng_from_string(std::mt19937_64& rng, const std::string& s, const std::filesystem::path& path) {
  std::istringstream is(s);
  is >> rng;
  if (is.fail()) throw DataError(path.string(), "train_state.rng_state", "unreadable RNG state");
}

// The epoch's plan: the order of the samples and one augmentation seed per position, both from the
// trainer's RNG, so a resumed epoch replays the same batches.
struct EpochPlan {
  std::vector<std::size_t> order;
  std::vector<std::uint64_t> aug_seed;
};

EpochPlan plan_epoch(std::size_t n, std::mt19937_64& rng) {
  EpochPlan p;
  p.order.resize(n);
  std::iota(p.order.begin(), p.order.end(), std::size_t{0});
  for (std::size_t i = n; i > 1; --i) {
    std::uniform_int_distribution<std::size_t> d(0, i - 1);
    std::swap(p.order[i - 1], p.order[d(rng)]);
  }
  p.aug_seed.resize(n);
  for (auto& s : p.aug_seed) s = rng();
  return p;
}

void move_optimizer_state(torch::optim::Adam& opt, const torch::Device& device) {
  for (auto& kv : opt.state()) {
    auto& st = static_cast<torch::optim::AdamParamState&>(*kv.second);
    st.exp_avg(st.exp_avg().to(device));
    st.exp_avg_sq(st.exp_avg_sq().to(device));
    if (st.max_exp_avg_sq().defined()) st.max_exp_avg_sq(st.max_exp_avg_sq().to(device));
  }
}

}  // namespace

TrainResult train_detector(const SampleSource& samples, const DetectorConfig& config,
                           const TrainRunOptions& o, PointPillars model) {
  validate(config, "train config");
  const std::size_t n = samples.size();
  if (n == 0) throw UsageError("train: no training samples");
  if (o.epochs < 1) throw UsageError("train: --epochs must be >= 1");
  if (o.out.empty()) throw UsageError("train: no output checkpoint path");
  const auto t_start = std::chrono::steady_clock::now();
  const auto& tc = config.train;
  torch::manual_seed(tc.seed);

  TrainState state;
  std::mt19937_64 rng(tc.seed);
  std::optional<LoadedCheckpoint> resumed;
  if (o.resume) {
    if (!std::filesystem::exists(o.out)) {
      throw UsageError("--resume: no checkpoint at " + o.out.string());
    }
    resumed = load_checkpoint(o.out, &config);
    if (!resumed->state) {
      throw DataError(o.out.string(), "train_state", "not a training checkpoint (no training state)");
    }
    state = *resumed->state;
    if (!state.rng_state.empty()) rng_from_string(rng, state.rng_state, o.out);
    model = resumed->model;
    log().info("resuming {} at epoch {} step {} (last loss {:.4f})", o.out.string(), state.epoch,
               state.step, state.last_loss);
  }
  if (!model) model = PointPillars(config);
  model->to(o.device);
  model->train();
  torch::optim::Adam optimizer(
      model->parameters(), torch::optim::AdamOptions(tc.lr).weight_decay(tc.weight_decay));
  if (resumed) {
    load_optimizer_state(o.out, optimizer);
    move_optimizer_state(optimizer, o.device);
  }

  const BevGrid grid = pillar_grid(o.range, config);
  const Anchors anchors = make_anchors(grid, config);
  const std::size_t bs = static_cast<std::size_t>(tc.batch_size);
  const std::int64_t steps_per_epoch = static_cast<std::int64_t>((n + bs - 1) / bs);
  const std::int64_t total_steps = steps_per_epoch * o.epochs;
  log().info("training profile {} on {} samples: grid {}x{} at {} m, {} anchors, batch {}, {} steps/epoch, "
             "epochs {}..{} on {}",
             config.name, n, grid.H, grid.W, grid.res_m, anchors.size(), bs, steps_per_epoch,
             state.epoch + 1, o.epochs, o.device.str());

  TrainResult result;
  auto save = [&](const TrainState& s) { save_checkpoint(o.out, model, &optimizer, &s); };

  Progress progress("train " + config.name,
                    static_cast<std::size_t>(std::max<std::int64_t>(0, total_steps - state.step)),
                    ProgressOptions{o.show_progress ? ProgressOptions::Mode::automatic
                                                    : ProgressOptions::Mode::silent});

  for (std::int64_t epoch = state.epoch; epoch < o.epochs; ++epoch) {
    const std::string epoch_rng = rng_to_string(rng);
    const EpochPlan plan = plan_epoch(n, rng);
    const std::int64_t first = state.step_in_epoch;

    auto prepare = [&samples, &plan, &config, &grid, &anchors, n, bs](std::int64_t s) {
      PreparedBatch pb;
      std::vector<Pillars> pillars;
      std::vector<AnchorTargets> targets;
      const std::size_t end = std::min(n, static_cast<std::size_t>(s + 1) * bs);
      for (std::size_t q = static_cast<std::size_t>(s) * bs; q < end; ++q) {
        TrainSample sample = samples.sample(plan.order[q]);
        if (config.train.augment.enabled) {
          std::mt19937_64 aug_rng(plan.aug_seed[q]);
          augment(sample, config.train.augment, aug_rng);
        }
        pillars.push_back(pillarize(sample.cloud, grid, config.pillar));
        pb.pillars_dropped += pillars.back().stats.pillars_dropped;
        pb.points_dropped += pillars.back().stats.pillar_full + pillars.back().stats.points_in_dropped_pillars;
        targets.push_back(assign_targets(anchors, sample.boxes, sample.ignored, config));
      }
      pb.pillars = collate(pillars);
      pb.targets = stack_targets(targets);
      return pb;
    };

    double epoch_loss = 0;
    std::int64_t epoch_steps = 0, pillars_dropped = 0, points_dropped = 0;
    std::future<PreparedBatch> next;
    if (first < steps_per_epoch) next = std::async(std::launch::async, prepare, first);
    for (std::int64_t s = first; s < steps_per_epoch; ++s) {
      PreparedBatch batch = next.get();
      // The loader prepares the next batch while this step runs.
      if (s + 1 < steps_per_epoch) next = std::async(std::launch::async, prepare, s + 1);
      pillars_dropped += batch.pillars_dropped;
      points_dropped += batch.points_dropped;

      const PillarBatch in = batch.pillars.to(o.device);
      const BatchTargets tg = batch.targets.to(o.device);
      optimizer.zero_grad();
      const HeadOutput out = model->forward(in);
      LossBreakdown loss = detection_loss(out, tg, config.loss);
      const double loss_v = loss.total.item<double>();
      if (!std::isfinite(loss_v)) {
        if (next.valid()) next.wait();
        throw Error("training diverged: loss is " + std::to_string(loss_v) + " at epoch " +
                    std::to_string(epoch + 1) + " step " + std::to_string(state.step + 1) +
                    "; the last good checkpoint is kept at " + o.out.string());
      }
      loss.total.backward();
      if (tc.grad_clip_norm > 0) {
        const double norm = torch::nn::utils::clip_grad_norm_(model->parameters(), tc.grad_clip_norm);
        if (!std::isfinite(norm)) {
          if (next.valid()) next.wait();
          throw Error("training diverged: gradient norm is " + std::to_string(norm) + " at step " +
                      std::to_string(state.step + 1) + "; the last good checkpoint is kept at " +
                      o.out.string());
        }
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
                     loss.dir.item<double>(), loss.num_positive};
      if (o.on_step) o.on_step(rep);
      progress.set_status(fmt::format("epoch {}/{} loss {:.4f} (cls {:.3f} box {:.3f} dir {:.3f})",
                                      epoch + 1, o.epochs, loss_v, rep.cls, rep.box, rep.dir));
      progress.advance();

      const double elapsed_s =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
      const bool stop_now = (o.stop && o.stop->load()) ||
                            (o.max_steps > 0 && state.step >= o.max_steps) ||
                            (o.max_seconds > 0 && elapsed_s >= o.max_seconds);
      if (stop_now && s + 1 < steps_per_epoch) {
        if (next.valid()) next.wait();
        save(state);
        result.interrupted = true;
        result.state = state;
        progress.finish();
        log().info("training stopped at epoch {} step {}; checkpoint {}", epoch + 1, state.step,
                   o.out.string());
        result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
        return result;
      }
      if (state.step % tc.checkpoint_every_steps == 0 && s + 1 < steps_per_epoch) save(state);
      if (stop_now) break;  // last step of the epoch: the epoch checkpoint below is the stop point
    }
    state.epoch = epoch + 1;
    state.step_in_epoch = 0;
    state.rng_state = rng_to_string(rng);
    save(state);
    log().info("epoch {}/{}: mean loss {:.4f} over {} steps{}", epoch + 1, o.epochs,
               epoch_steps ? epoch_loss / epoch_steps : 0.0, epoch_steps,
               pillars_dropped || points_dropped
                   ? fmt::format("; dropped {} pillars over the cap and {} points", pillars_dropped,
                                 points_dropped)
                   : std::string());
    const double elapsed_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    if ((o.stop && o.stop->load()) || (o.max_steps > 0 && state.step >= o.max_steps) ||
        (o.max_seconds > 0 && elapsed_s >= o.max_seconds)) {
      result.interrupted = state.epoch < o.epochs;
      break;
    }
  }
  progress.finish();
  result.state = state;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return result;
}

}  // namespace lde::nn
