#include "lde/nn/cp_train.hpp"

#include <chrono>
#include <cmath>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "train_loop.hpp"

namespace lde::nn {

void validate(const CpTrainOptions& o) {
  auto in01 = [](double v) { return std::isfinite(v) && v >= 0.0 && v <= 1.0; };
  if (!in01(o.keep_min)) throw ConfigError("train-cp", "keep_min", "must be in [0, 1]");
  if (!in01(o.keep_max)) throw ConfigError("train-cp", "keep_max", "must be in [0, 1]");
  if (o.keep_min > o.keep_max) throw ConfigError("train-cp", "keep_min", "must be <= keep_max");
  if (!in01(o.random_cells_prob)) {
    throw ConfigError("train-cp", "random_cells_prob", "must be in [0, 1]");
  }
  eval::validate(o.ground_truth);
}

CpSample cp_sample(const core::Frame& frame, const eval::GroundTruthOptions& gt) {
  const CpInput in = cp_input(frame);
  CpSample s;
  for (const auto* c : in.clouds) s.clouds.push_back(*c);
  s.T_learner_from_agent = in.T_learner_from_agent;
  s.agent_ids = in.agent_ids;
  s.boxes = eval::learner_ground_truth(frame, gt);
  s.key = frame.sequence + "/" + std::to_string(frame.index);
  return s;
}

void augment_cooperative(CpSample& s, const AugmentOptions& o, std::mt19937_64& rng) {
  // Same draws, in the same order, as lde::nn::augment (flip, rotation, scaling).
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const bool flip = o.flip_y && u01(rng) < 0.5;
  const double rot = o.rotation_rad > 0 ? (2 * u01(rng) - 1) * o.rotation_rad : 0.0;
  const double scale = o.scale_min + (o.scale_max - o.scale_min) * u01(rng);
  const double c = std::cos(rot), sn = std::sin(rot);
  const Eigen::Matrix3d F = Eigen::Vector3d(1.0, flip ? -1.0 : 1.0, 1.0).asDiagonal();
  Eigen::Matrix3d R;
  R << c, -sn, 0, sn, c, 0, 0, 0, 1;
  // A cloud in its own frame: learner by s·R·F, any other agent by s·F.
  auto map_cloud = [](core::PointCloud& cloud, const Eigen::Matrix3d& M) {
    float* p = cloud.data();
    for (std::size_t i = 0; i < cloud.size(); ++i, p += 4) {
      const Eigen::Vector3d q = M * Eigen::Vector3d(p[0], p[1], p[2]);
      p[0] = static_cast<float>(q.x());
      p[1] = static_cast<float>(q.y());
      p[2] = static_cast<float>(q.z());
    }
  };
  for (std::size_t a = 0; a < s.clouds.size(); ++a) {
    map_cloud(s.clouds[a], a == 0 ? Eigen::Matrix3d(scale * R * F) : Eigen::Matrix3d(scale * F));
  }
  for (std::size_t a = 1; a < s.T_learner_from_agent.size(); ++a) {
    auto& T = s.T_learner_from_agent[a];
    Eigen::Isometry3d T2 = Eigen::Isometry3d::Identity();
    T2.linear() = R * F * T.linear() * F;
    T2.translation() = scale * (R * F * T.translation());
    T = T2;
  }
  for (auto& b : s.boxes) {
    const double x = b.x, y = flip ? -b.y : b.y, yaw = flip ? -b.yaw : b.yaw;
    b.x = (c * x - sn * y) * scale;
    b.y = (sn * x + c * y) * scale;
    b.z *= scale;
    b.l *= scale;
    b.w *= scale;
    b.h *= scale;
    b.yaw = core::normalize_angle(yaw + rot);
  }
}

torch::Tensor training_keep_mask(const AgentMaps& maps, const CpTrainOptions& o,
                                 std::mt19937_64& rng) {
  const auto N = maps.agents();
  const auto H = maps.valid.size(1), W = maps.valid.size(2), L = H * W;
  auto keep = torch::zeros({N, H, W}, torch::TensorOptions().dtype(torch::kBool).device(maps.valid.device()));
  keep[0].fill_(true);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (std::int64_t i = 1; i < N; ++i) {
    const double f = o.keep_min + (o.keep_max - o.keep_min) * u01(rng);
    const bool random_cells = u01(rng) < o.random_cells_prob || !maps.utility.defined();
    const auto K = static_cast<std::int64_t>(std::llround(f * static_cast<double>(L)));
    if (K <= 0) continue;
    torch::Tensor score;
    if (random_cells) {
      // Uniform scores from the trainer's RNG (reproducible across resumes).
      std::vector<float> r(static_cast<std::size_t>(L));
      for (auto& v : r) v = static_cast<float>(u01(rng));
      score = torch::from_blob(r.data(), {L}, torch::kFloat32).clone().to(maps.valid.device());
    } else {
      score = maps.utility[i].reshape({L}).to(torch::kFloat32);
    }
    // Cells the agent does not cover cannot be sent: rank them last.
    score = torch::where(maps.valid[i].reshape({L}), score, torch::full({}, -1.0f, score.options()));
    const auto top = std::get<1>(score.topk(std::min(K, L)));
    keep[i].view({L}).index_fill_(0, top, true);
  }
  return keep.logical_and(maps.valid);
}

CooperativeModel initial_cp_model(const std::string& init, const DetectorConfig& config,
                                  const FusionOptions& fusion) {
  // Fresh weights (all of them, or the fusion's) from the profile's seed, as train_cp draws a fresh
  // model's: LibTorch's default generator starts from a random seed in every process, so without
  // this two runs of the same command started from different fusion weights.
  torch::manual_seed(config.train.seed);
  if (init.empty()) return CooperativeModel(config, fusion);
  const std::string kind = checkpoint_kind(init);
  if (kind == "lde-cp") return load_cp_checkpoint(init, &config).model;
  LoadedCheckpoint single = load_checkpoint(init, &config);
  log().info("CP model initialised from single-agent checkpoint {} (fresh fusion)", init);
  return CooperativeModel(single.model, fusion);
}

namespace {

struct PreparedCpBatch {
  std::vector<Pillars> pillars;  // every agent of every frame, in order
  std::vector<std::vector<Eigen::Isometry3d>> poses;
  std::vector<std::vector<int>> ids;
  std::vector<std::uint64_t> mask_seed;
  BatchTargets targets;
  std::int64_t agents = 0;
};

}  // namespace

TrainResult train_cp(const core::Dataset& dataset, const std::string& split,
                     const DetectorConfig& config, const CpTrainOptions& options_in,
                     const TrainRunOptions& o, CooperativeModel model) {
  validate(config, "train-cp config");
  CpTrainOptions options = options_in;
  options.ground_truth.range = dataset.info().bev_range;
  validate(options);
  const std::vector<std::size_t> indices = core::split_indices(dataset, split, options.limit);
  const std::size_t n = indices.size();
  if (n == 0) throw UsageError("train-cp: no frames in split '" + split + "'");
  const auto t_start = std::chrono::steady_clock::now();
  const auto& tc = config.train;
  TrainState state;
  std::mt19937_64 rng;
  const auto resumed = detail::begin_run("train-cp", n, config, o, state, rng,
                                         [](const auto& path, const DetectorConfig* expected) {
                                           return load_cp_checkpoint(path, expected);
                                         });
  if (resumed) model = resumed->model;
  if (!model) model = CooperativeModel(config, options.fusion);
  model->to(o.device);
  model->train();
  torch::optim::Adam optimizer(model->parameters(),
                               torch::optim::AdamOptions(tc.lr).weight_decay(tc.weight_decay));
  if (resumed) {
    detail::restore_optimizer(optimizer, o, state);
  }

  const core::BevRange range = options.ground_truth.range;
  const BevGrid grid = pillar_grid(range, config);
  const Anchors anchors = make_anchors(grid, config);
  const std::size_t bs = static_cast<std::size_t>(tc.batch_size);
  log().info("training CP profile {} on {} frames of {}: grid {}x{} at {} m, batch {}, ground truth "
             "visible to {}, keep ~U({}, {}), random cells p={}, on {} with {} threads; {}",
             config.name, n, split, grid.H, grid.W, grid.res_m, bs,
             eval::to_string(options.ground_truth.visible_to), options.keep_min, options.keep_max,
             options.random_cells_prob, o.device.str(), torch::get_num_threads(),
             describe_run_limits(state.step, static_cast<std::int64_t>((n + bs - 1) / bs), o));

  std::int64_t frames_seen = 0, agents_seen = 0;
  detail::LoopSpec<PreparedCpBatch> spec;
  spec.what = "CP training";
  spec.progress = "train-cp " + config.name;
  spec.samples = n;
  spec.batch_size = bs;
  spec.prepare = [&dataset, &indices, &config, &grid, &anchors, &options, bs](
                     std::int64_t s, const detail::EpochPlan& plan) {
    PreparedCpBatch pb;
    std::vector<AnchorTargets> targets;
    // plan.order is this rank's shard when training data-parallel.
    const std::size_t end = std::min(plan.order.size(), static_cast<std::size_t>(s + 1) * bs);
    for (std::size_t q = static_cast<std::size_t>(s) * bs; q < end; ++q) {
      CpSample sample = cp_sample(dataset.frame(indices[plan.order[q]]), options.ground_truth);
      std::mt19937_64 frame_rng(plan.seed[q]);
      if (config.train.augment.enabled) augment_cooperative(sample, config.train.augment, frame_rng);
      for (const auto& c : sample.clouds) pb.pillars.push_back(pillarize(c, grid, config.pillar));
      pb.agents += static_cast<std::int64_t>(sample.clouds.size());
      pb.poses.push_back(sample.T_learner_from_agent);
      pb.ids.push_back(sample.agent_ids);
      pb.mask_seed.push_back(frame_rng());
      targets.push_back(assign_targets(anchors, sample.boxes, {}, config));
    }
    pb.targets = stack_targets(targets);
    return pb;
  };
  spec.loss = [&](PreparedCpBatch& batch) {
    const std::vector<AgentMaps> maps =
        model->encode_pillars(batch.pillars, batch.poses, batch.ids, range, /*with_utility=*/true);
    std::vector<torch::Tensor> keep;
    for (std::size_t b = 0; b < maps.size(); ++b) {
      std::mt19937_64 mask_rng(batch.mask_seed[b]);
      keep.push_back(training_keep_mask(maps[b], options, mask_rng));
    }
    return detection_loss(model->fuse(maps, keep), batch.targets.to(o.device), config.loss);
  };
  spec.save = [&](const TrainState& s) { save_cp_checkpoint(o.out, model, &optimizer, &s); };
  spec.on_batch = [&](const PreparedCpBatch& b) {
    frames_seen += static_cast<std::int64_t>(b.poses.size());
    agents_seen += b.agents;
  };
  spec.epoch_note = [&] {
    std::string note = frames_seen ? fmt::format(", {:.2f} agents per frame",
                                                 static_cast<double>(agents_seen) / static_cast<double>(frames_seen))
                                   : std::string();
    frames_seen = agents_seen = 0;
    return note;
  };
  return detail::run_loop(spec, optimizer, model->parameters(), tc, o, state, rng, t_start,
                          model.ptr().get());
}

}  // namespace lde::nn
