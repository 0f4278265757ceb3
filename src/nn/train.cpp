#include "lde/nn/train.hpp"

#include <chrono>
#include <cmath>
#include <numeric>
#include <optional>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "lde/nn/batchnorm.hpp"
#include "train_loop.hpp"

namespace lde::nn {

// ---------------------------------------------------------------------------------------------
// Samples

DatasetSamples::DatasetSamples(const core::Dataset& dataset, const std::string& split,
                               std::size_t limit, eval::GroundTruthOptions gt)
    : dataset_(dataset), indices_(core::split_indices(dataset, split, limit)), gt_(gt) {
  eval::validate(gt_);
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

}  // namespace

TrainResult train_detector(const SampleSource& samples, const DetectorConfig& config,
                           const TrainRunOptions& o, PointPillars model) {
  validate(config, "train config");
  const std::size_t n = samples.size();
  const auto t_start = std::chrono::steady_clock::now();
  const auto& tc = config.train;
  TrainState state;
  std::mt19937_64 rng;
  const auto resumed = detail::begin_run("train", n, config, o, state, rng,
                                         [](const auto& path, const DetectorConfig* expected) {
                                           return load_checkpoint(path, expected);
                                         });
  if (resumed) model = resumed->model;
  if (model && !model->config().same_architecture(config)) {
    throw UsageError("train: the model's architecture (profile " + model->config().name +
                     ") differs from the training config's (" + config.name + ")");
  }
  if (!model) model = PointPillars(config);
  model->to(o.device);
  model->train();
  torch::optim::Adam optimizer(
      model->parameters(), torch::optim::AdamOptions(tc.lr).weight_decay(tc.weight_decay));
  if (resumed) {
    detail::restore_optimizer(optimizer, o, state);
  }

  const BevGrid grid = pillar_grid(o.range, config);
  const Anchors anchors = make_anchors(grid, config);
  const std::size_t bs = static_cast<std::size_t>(tc.batch_size);
  const auto steps_per_epoch = static_cast<std::int64_t>((n + bs - 1) / bs);
  log().info("training profile {} on {} samples: grid {}x{} at {} m, {} anchors, batch {}, on {} with {} "
             "threads; {}",
             config.name, n, grid.H, grid.W, grid.res_m, anchors.size(), bs, o.device.str(),
             torch::get_num_threads(), describe_run_limits(state.step, steps_per_epoch, o));

  std::int64_t pillars_dropped = 0, points_dropped = 0;
  detail::LoopSpec<PreparedBatch> spec;
  spec.what = "training";
  spec.progress = "train " + config.name;
  spec.samples = n;
  spec.batch_size = bs;
  spec.prepare = [&samples, &config, &grid, &anchors, bs](std::int64_t s, const detail::EpochPlan& plan) {
    PreparedBatch pb;
    std::vector<Pillars> pillars;
    std::vector<AnchorTargets> targets;
    // plan.order is this rank's shard when training data-parallel.
    const std::size_t end = std::min(plan.order.size(), static_cast<std::size_t>(s + 1) * bs);
    for (std::size_t q = static_cast<std::size_t>(s) * bs; q < end; ++q) {
      TrainSample sample = samples.sample(plan.order[q]);
      if (config.train.augment.enabled) {
        std::mt19937_64 aug_rng(plan.seed[q]);
        augment(sample, config.train.augment, aug_rng);
      }
      pillars.push_back(pillarize(sample.cloud, grid, config.pillar));
      pb.pillars_dropped += pillars.back().stats.pillars_dropped;
      pb.points_dropped += pillars.back().stats.pillar_full + pillars.back().stats.points_in_dropped_pillars;
      targets.push_back(assign_targets(anchors, sample.boxes, sample.ignored, config, sample.weights));
    }
    pb.pillars = collate(pillars);
    pb.targets = stack_targets(targets);
    return pb;
  };
  spec.loss = [&](PreparedBatch& batch) {
    const HeadOutput out = model->forward(batch.pillars.to(o.device));
    return detection_loss(out, batch.targets.to(o.device), config.loss);
  };
  spec.save = [&](const TrainState& s) { save_checkpoint(o.out, model, &optimizer, &s); };
  spec.on_batch = [&](const PreparedBatch& b) {
    pillars_dropped += b.pillars_dropped;
    points_dropped += b.points_dropped;
  };
  spec.epoch_note = [&] {
    std::string note = pillars_dropped || points_dropped
                           ? fmt::format("; dropped {} pillars over the cap and {} points",
                                         pillars_dropped, points_dropped)
                           : std::string();
    pillars_dropped = points_dropped = 0;
    return note;
  };
  TrainResult result = detail::run_loop(spec, optimizer, model->parameters(), tc, o, state, rng,
                                        t_start, model.ptr().get());
  // At the planned end (the epochs, or --max-steps); a time box or Ctrl-C is meant to be resumed,
  // and a resumed run must continue from the running averages the uninterrupted run would have.
  const bool ended = result.stop == StopReason::completed || result.stop == StopReason::max_steps;
  if (o.precise_bn_samples > 0 && ended) {
    // The first samples in dataset order, each rank its DistributedSampler shard of them (the same
    // number of batches on every rank), normalised over all ranks under SyncBN.
    const std::size_t m = std::min(n, o.precise_bn_samples);
    std::vector<std::size_t> positions(m);
    std::iota(positions.begin(), positions.end(), std::size_t{0});
    if (o.distributed) positions = shard_positions(m, o.distributed->rank(), o.distributed->world_size());
    std::optional<SyncBatchNormScope> sync_bn;
    if (o.distributed && o.sync_batchnorm) sync_bn.emplace(*o.distributed);
    Progress progress("precise BN", positions.size(),
                      ProgressOptions{o.show_progress ? ProgressOptions::Mode::automatic
                                                      : ProgressOptions::Mode::silent});
    const int layers = recompute_batchnorm(*model, [&] {
      for (std::size_t b = 0; b < positions.size(); b += bs) {
        std::vector<Pillars> pillars;
        for (std::size_t k = b; k < std::min(positions.size(), b + bs); ++k) {
          pillars.push_back(pillarize(samples.sample(positions[k]).cloud, grid, config.pillar));
        }
        (void)model->forward(collate(pillars).to(o.device));
        progress.advance(pillars.size());
      }
    });
    progress.finish();
    log().info("precise BN: the statistics of {} BatchNorm layers recomputed over {} training samples",
               layers, m);
    if (!o.distributed || o.distributed->is_main()) save_checkpoint(o.out, model, &optimizer, &result.state);
  }
  return result;
}

}  // namespace lde::nn
