#include "lde/nn/cp_train.hpp"

#include <chrono>
#include <cmath>
#include <future>
#include <numeric>
#include <sstream>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"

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
  if (init.empty()) return CooperativeModel(config, fusion);
  const std::string kind = checkpoint_kind(init);
  if (kind == "lde-cp") return load_cp_checkpoint(init, &config).model;
  LoadedCheckpoint single = load_checkpoint(init, &config);
  log().info("CP model initialised from single-agent checkpoint {} (fresh fusion)", init);
  return CooperativeModel(single.model, fusion);
}

namespace {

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

struct EpochPlan {
  std::vector<std::size_t> order;
  std::vector<std::uint64_t> seed;  // per position: augmentation and keep masks
};

EpochPlan plan_epoch(std::size_t n, std::mt19937_64& rng) {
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

struct PreparedCpBatch {
  std::vector<Pillars> pillars;  // every agent of every frame, in order
  std::vector<std::vector<Eigen::Isometry3d>> poses;
  std::vector<std::vector<int>> ids;
  std::vector<std::uint64_t> mask_seed;
  BatchTargets targets;
  std::int64_t agents = 0;
};

void move_optimizer_state(torch::optim::Adam& opt, const torch::Device& device) {
  for (auto& kv : opt.state()) {
    auto& st = static_cast<torch::optim::AdamParamState&>(*kv.second);
    st.exp_avg(st.exp_avg().to(device));
    st.exp_avg_sq(st.exp_avg_sq().to(device));
    if (st.max_exp_avg_sq().defined()) st.max_exp_avg_sq(st.max_exp_avg_sq().to(device));
  }
}

}  // namespace

TrainResult train_cp(const core::Dataset& dataset, const std::string& split,
                     const DetectorConfig& config, const CpTrainOptions& options_in,
                     const TrainRunOptions& o, CooperativeModel model) {
  validate(config, "train-cp config");
  CpTrainOptions options = options_in;
  options.ground_truth.range = dataset.info().bev_range;
  validate(options);
  std::vector<std::size_t> indices = dataset.split(split);
  if (options.limit > 0 && indices.size() > options.limit) indices.resize(options.limit);
  const std::size_t n = indices.size();
  if (n == 0) throw UsageError("train-cp: no frames in split '" + split + "'");
  if (o.epochs < 1) throw UsageError("train-cp: --epochs must be >= 1");
  if (o.out.empty()) throw UsageError("train-cp: no output checkpoint path");
  const auto t_start = std::chrono::steady_clock::now();
  const auto& tc = config.train;
  torch::manual_seed(tc.seed);

  TrainState state;
  std::mt19937_64 rng(tc.seed);
  bool resumed = false;
  if (o.resume) {
    if (!std::filesystem::exists(o.out)) throw UsageError("--resume: no checkpoint at " + o.out.string());
    LoadedCpCheckpoint ck = load_cp_checkpoint(o.out, &config);
    if (!ck.state) throw DataError(o.out.string(), "train_state", "not a training checkpoint");
    state = *ck.state;
    if (!state.rng_state.empty()) rng_from_string(rng, state.rng_state, o.out);
    model = ck.model;
    resumed = true;
    log().info("resuming {} at epoch {} step {} (last loss {:.4f})", o.out.string(), state.epoch,
               state.step, state.last_loss);
  }
  if (!model) model = CooperativeModel(config, options.fusion);
  model->to(o.device);
  model->train();
  torch::optim::Adam optimizer(model->parameters(),
                               torch::optim::AdamOptions(tc.lr).weight_decay(tc.weight_decay));
  if (resumed) {
    load_cp_optimizer_state(o.out, optimizer);
    move_optimizer_state(optimizer, o.device);
  }

  const core::BevRange range = options.ground_truth.range;
  const BevGrid grid = pillar_grid(range, config);
  const Anchors anchors = make_anchors(grid, config);
  const std::size_t bs = static_cast<std::size_t>(tc.batch_size);
  const std::int64_t steps_per_epoch = static_cast<std::int64_t>((n + bs - 1) / bs);
  const std::int64_t total_steps = steps_per_epoch * o.epochs;
  log().info("training CP profile {} on {} frames of {}: grid {}x{} at {} m, batch {}, {} steps/epoch, "
             "epochs {}..{}, ground truth visible to {}, keep ~U({}, {}), random cells p={}",
             config.name, n, split, grid.H, grid.W, grid.res_m, bs, steps_per_epoch, state.epoch + 1,
             o.epochs, eval::to_string(options.ground_truth.visible_to), options.keep_min,
             options.keep_max, options.random_cells_prob);

  TrainResult result;
  auto save = [&](const TrainState& s) { save_cp_checkpoint(o.out, model, &optimizer, &s); };
  Progress progress("train-cp " + config.name,
                    static_cast<std::size_t>(std::max<std::int64_t>(0, total_steps - state.step)),
                    ProgressOptions{o.show_progress ? ProgressOptions::Mode::automatic
                                                    : ProgressOptions::Mode::silent});

  for (std::int64_t epoch = state.epoch; epoch < o.epochs; ++epoch) {
    const std::string epoch_rng = rng_to_string(rng);
    const EpochPlan plan = plan_epoch(n, rng);
    const std::int64_t first = state.step_in_epoch;

    auto prepare = [&dataset, &indices, &plan, &config, &grid, &anchors, &options, n, bs](std::int64_t s) {
      PreparedCpBatch pb;
      std::vector<AnchorTargets> targets;
      const std::size_t end = std::min(n, static_cast<std::size_t>(s + 1) * bs);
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

    double epoch_loss = 0;
    std::int64_t epoch_steps = 0, epoch_agents = 0;
    std::future<PreparedCpBatch> next;
    if (first < steps_per_epoch) next = std::async(std::launch::async, prepare, first);
    for (std::int64_t s = first; s < steps_per_epoch; ++s) {
      PreparedCpBatch batch = next.get();
      if (s + 1 < steps_per_epoch) next = std::async(std::launch::async, prepare, s + 1);
      epoch_agents += batch.agents;

      optimizer.zero_grad();
      const std::vector<AgentMaps> maps =
          model->encode_pillars(batch.pillars, batch.poses, batch.ids, range, /*with_utility=*/true);
      std::vector<torch::Tensor> keep;
      for (std::size_t b = 0; b < maps.size(); ++b) {
        std::mt19937_64 mask_rng(batch.mask_seed[b]);
        keep.push_back(training_keep_mask(maps[b], options, mask_rng));
      }
      const HeadOutput out = model->fuse(maps, keep);
      const BatchTargets tg = batch.targets.to(o.device);
      LossBreakdown loss = detection_loss(out, tg, config.loss);
      const double loss_v = loss.total.item<double>();
      if (!std::isfinite(loss_v)) {
        if (next.valid()) next.wait();
        throw Error("CP training diverged: loss is " + std::to_string(loss_v) + " at epoch " +
                    std::to_string(epoch + 1) + " step " + std::to_string(state.step + 1) +
                    "; the last good checkpoint is kept at " + o.out.string());
      }
      loss.total.backward();
      if (tc.grad_clip_norm > 0) {
        const double norm = torch::nn::utils::clip_grad_norm_(model->parameters(), tc.grad_clip_norm);
        if (!std::isfinite(norm)) {
          if (next.valid()) next.wait();
          throw Error("CP training diverged: gradient norm is " + std::to_string(norm) +
                      " at step " + std::to_string(state.step + 1) +
                      "; the last good checkpoint is kept at " + o.out.string());
        }
      }
      optimizer.step();

      ++state.step;
      state.step_in_epoch = s + 1;
      state.last_loss = loss_v;
      state.rng_state = epoch_rng;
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
        log().info("CP training stopped at epoch {} step {}; checkpoint {}", epoch + 1, state.step,
                   o.out.string());
        result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
        return result;
      }
      if (state.step % tc.checkpoint_every_steps == 0 && s + 1 < steps_per_epoch) save(state);
      if (stop_now) break;
    }
    state.epoch = epoch + 1;
    state.step_in_epoch = 0;
    state.rng_state = rng_to_string(rng);
    save(state);
    log().info("CP epoch {}/{}: mean loss {:.4f} over {} steps, {:.2f} agents per frame", epoch + 1,
               o.epochs, epoch_steps ? epoch_loss / epoch_steps : 0.0, epoch_steps,
               epoch_steps ? static_cast<double>(epoch_agents) / static_cast<double>(std::min<std::size_t>(n, epoch_steps * bs)) : 0.0);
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
