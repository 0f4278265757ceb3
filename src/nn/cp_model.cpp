#include "lde/nn/cp_model.hpp"

#include "archive.hpp"
#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "lde/nn/cp_sharing.hpp"
#include "lde/nn/pillars.hpp"

namespace lde::nn {

CpInput cp_input(const core::Frame& frame) {
  if (frame.agents.empty()) {
    throw DataError(frame.sequence + "/" + std::to_string(frame.index), "agents",
                    "a frame without agents has no learner");
  }
  CpInput in;
  const Eigen::Isometry3d& T_world_from_learner = frame.learner().T_world_from_sensor;
  for (const auto& a : frame.agents) {
    in.clouds.push_back(&a.cloud);
    in.T_learner_from_agent.push_back(relative_pose(T_world_from_learner, a.T_world_from_sensor));
    in.agent_ids.push_back(a.id);
  }
  in.T_learner_from_agent[0] = Eigen::Isometry3d::Identity();
  return in;
}

// ---------------------------------------------------------------------------------------------
// Model

CooperativeModelImpl::CooperativeModelImpl(const DetectorConfig& config, const FusionOptions& fusion)
    : CooperativeModelImpl(PointPillars(config), fusion) {}

CooperativeModelImpl::CooperativeModelImpl(PointPillars single, const FusionOptions& options) {
  if (!single) throw UsageError("CooperativeModel: no detector");
  detector = register_module("detector", std::move(single));
  fusion = register_module(
      "fusion", AttentionFusion(detector->backbone_2d->out_channels(), options));
}

torch::Tensor CooperativeModelImpl::utility(const torch::Tensor& features) {
  return utility_map(detector->dense_head->forward(fusion->single(features)));
}

std::vector<AgentMaps> CooperativeModelImpl::encode(const std::vector<CpInput>& frames,
                                                    const core::BevRange& range,
                                                    bool with_utility) {
  const BevGrid pillar = pillar_grid(range, config());
  std::vector<Pillars> pillars;
  std::vector<std::vector<Eigen::Isometry3d>> poses;
  std::vector<std::vector<int>> ids;
  for (const auto& f : frames) {
    if (f.clouds.empty() || f.clouds.size() != f.T_learner_from_agent.size()) {
      throw UsageError("CooperativeModel::encode: a frame needs one pose per cloud and a learner");
    }
    for (const auto* c : f.clouds) pillars.push_back(pillarize(*c, pillar, config().pillar));
    poses.push_back(f.T_learner_from_agent);
    ids.push_back(f.agent_ids);
  }
  return encode_pillars(pillars, poses, ids, range, with_utility);
}

std::vector<AgentMaps> CooperativeModelImpl::encode_pillars(
    const std::vector<Pillars>& pillars, const std::vector<std::vector<Eigen::Isometry3d>>& poses,
    const std::vector<std::vector<int>>& agent_ids, const core::BevRange& range, bool with_utility) {
  if (poses.empty()) return {};
  const DetectorConfig& cfg = config();
  const BevGrid pillar = pillar_grid(range, cfg);
  const BevGrid out_grid = pillar.downsampled(cfg.backbone.output_stride());
  std::size_t n_total = 0;
  for (const auto& p : poses) {
    if (p.empty()) throw UsageError("CooperativeModel::encode: a frame without agents");
    n_total += p.size();
  }
  if (n_total != pillars.size()) {
    throw UsageError("CooperativeModel::encode: " + std::to_string(pillars.size()) +
                     " agents' pillars for " + std::to_string(n_total) + " poses");
  }
  for (const auto& p : pillars) {
    if (!(p.grid == pillar)) throw UsageError("CooperativeModel::encode: pillars on another grid");
  }
  const torch::Device device = detector->dense_head->conv_cls->weight.device();
  const PillarBatch batch = collate(pillars).to(device);
  const torch::Tensor F = detector->encoder()->forward(batch);  // T×C×H'×W'
  TORCH_CHECK(F.size(2) == out_grid.H && F.size(3) == out_grid.W, "encoder output ", F.sizes(),
              " does not match the output grid ", out_grid.H, "×", out_grid.W);
  torch::Tensor D;
  if (with_utility) {
    torch::NoGradGuard no_grad;
    D = utility(F.detach());  // T×H'×W'
  }
  std::vector<AgentMaps> out;
  std::int64_t offset = 0;
  for (std::size_t fi = 0; fi < poses.size(); ++fi) {
    const auto& T_learner_from_agent = poses[fi];
    const auto n = static_cast<std::int64_t>(T_learner_from_agent.size());
    AgentMaps m;
    m.grid = out_grid;
    if (fi < agent_ids.size()) m.agent_ids = agent_ids[fi];
    const auto Ff = F.slice(0, offset, offset + n);
    auto valid0 = torch::ones({1, out_grid.H, out_grid.W},
                              torch::TensorOptions().dtype(torch::kBool).device(device));
    if (n == 1) {
      m.features = Ff;
      m.valid = valid0;
      if (with_utility) m.utility = D.slice(0, offset, offset + 1);
    } else {
      // The learner's own maps stay as they are; the others are warped, features and utility
      // apart (a C+1-channel map would take the features out of channels-last, the layout the
      // backbone gives and the fusion reads).
      const std::span<const Eigen::Isometry3d> others_poses(T_learner_from_agent.data() + 1,
                                                             static_cast<std::size_t>(n - 1));
      const ProjectedBev p = project_to_learner(Ff.slice(0, 1), others_poses, out_grid);
      m.features = torch::cat({Ff.slice(0, 0, 1), p.values}, 0);
      m.valid = torch::cat({valid0, p.valid}, 0);
      if (with_utility) {
        const ProjectedBev u = project_to_learner(D.slice(0, offset + 1, offset + n).unsqueeze(1),
                                                  others_poses, out_grid);
        m.utility = torch::cat({D.slice(0, offset, offset + 1), u.values.select(1, 0).detach()}, 0)
                        .clamp(0.0, 1.0);
      }
    }
    if (m.agent_ids.size() != static_cast<std::size_t>(n)) {
      m.agent_ids.resize(static_cast<std::size_t>(n));
      for (std::int64_t i = 0; i < n; ++i) m.agent_ids[static_cast<std::size_t>(i)] = static_cast<int>(i);
    }
    out.push_back(std::move(m));
    offset += n;
  }
  return out;
}

HeadOutput CooperativeModelImpl::fuse(const std::vector<AgentMaps>& maps,
                                      const std::vector<torch::Tensor>& keep) {
  TORCH_CHECK(!maps.empty(), "CooperativeModel::fuse: no frames");
  TORCH_CHECK(keep.empty() || keep.size() == maps.size(), "CooperativeModel::fuse: ", keep.size(),
              " keep masks for ", maps.size(), " frames");
  std::vector<torch::Tensor> fused;
  fused.reserve(maps.size());
  for (std::size_t b = 0; b < maps.size(); ++b) {
    torch::Tensor present = maps[b].valid;
    if (!keep.empty() && keep[b].defined()) {
      TORCH_CHECK(keep[b].sizes() == present.sizes(), "CooperativeModel::fuse: keep mask ",
                  keep[b].sizes(), " for maps ", present.sizes());
      present = present.logical_and(keep[b].to(present.device()).to(torch::kBool));
    }
    fused.push_back(fusion->forward(maps[b].features, present));
  }
  return detector->dense_head->forward(torch::cat(fused, 0));
}

// ---------------------------------------------------------------------------------------------
// Checkpoints (the PointPillars archive layout, src/nn/archive.hpp, plus the fusion options)

namespace {

constexpr const char* kKind = "lde-cp";
constexpr std::int64_t kCpFormatVersion = 1;
constexpr const char* kWhat = "CP model (lde train-cp)";
constexpr const char* kFusionKey = "lde_fusion";

}  // namespace

std::string checkpoint_kind(const std::filesystem::path& path) {
  auto ar = archive::open(path);
  const std::string k = archive::kind_of(ar);
  if (k.empty()) throw DataError(path.string(), archive::kKindKey, "not an LDE checkpoint");
  return k;
}

void save_cp_checkpoint(const std::filesystem::path& path, CooperativeModel& model,
                        torch::optim::Adam* optimizer, const TrainState* state) {
  auto ar = archive::begin(kKind, kCpFormatVersion, model->config());
  {
    const FusionOptions& f = model->fusion_options();
    torch::serialize::OutputArchive fo;
    fo.write("heads", c10::IValue(static_cast<std::int64_t>(f.heads)));
    fo.write("ffn_ratio", c10::IValue(static_cast<std::int64_t>(f.ffn_ratio)));
    fo.write("skip_single_locations", c10::IValue(f.skip_single_locations));
    ar.write(kFusionKey, fo);
  }
  archive::finish_and_save(path, ar, *model, optimizer, state);
}

LoadedCpCheckpoint load_cp_checkpoint(const std::filesystem::path& path,
                                      const DetectorConfig* expected) {
  auto ar = archive::open(path);
  LoadedCpCheckpoint out;
  out.config = archive::read_header(ar, path, kKind, kCpFormatVersion, kWhat);
  archive::check_architecture(out.config, expected, path);
  torch::serialize::InputArchive fo;
  if (!ar.try_read(kFusionKey, fo)) throw DataError(path.string(), kFusionKey, "missing");
  try {
    out.fusion.heads = static_cast<int>(archive::read_value(fo, "heads", path, kFusionKey).toInt());
    out.fusion.ffn_ratio =
        static_cast<int>(archive::read_value(fo, "ffn_ratio", path, kFusionKey).toInt());
    out.fusion.skip_single_locations =
        archive::read_value(fo, "skip_single_locations", path, kFusionKey).toBool();
  } catch (const c10::Error&) {
    throw DataError(path.string(), kFusionKey, "fusion options of the wrong type");
  }
  try {
    out.model = CooperativeModel(out.config, out.fusion);
  } catch (const ConfigError& e) {
    throw DataError(path.string(), kFusionKey, std::string("invalid fusion options: ") + e.what());
  }
  archive::load_module(ar, *out.model, path);
  out.state = archive::read_train_state(ar, path);
  return out;
}

// ---------------------------------------------------------------------------------------------
// Inference

CpDetector::CpDetector(CooperativeModel model, torch::Device device)
    : model_(std::move(model)), device_(device) {
  if (!model_) throw UsageError("CpDetector: no model");
  model_->to(device_);
  model_->eval();
}

CpDetector CpDetector::load(const std::filesystem::path& checkpoint, torch::Device device) {
  return CpDetector(load_cp_checkpoint(checkpoint).model, device);
}

const Anchors& CpDetector::anchors(const core::BevRange& range) {
  if (!anchors_ || !(anchors_->first == range)) {
    anchors_.emplace(range, make_anchors(pillar_grid(range, config()), config()));
  }
  return anchors_->second;
}

std::vector<DetectedBox> CpDetector::detect(const core::Frame& frame, const core::BevRange& range,
                                            const SharingHook& hook) {
  c10::InferenceMode inference;  // no autograd bookkeeping at all
  model_->eval();
  const std::vector<CpInput> in{cp_input(frame)};
  auto maps = model_->encode(in, range, /*with_utility=*/static_cast<bool>(hook));
  std::vector<torch::Tensor> keep;
  if (hook) keep.push_back(hook(frame, maps[0]));
  const HeadOutput out = model_->fuse(maps, keep);
  std::vector<DetectedBox> boxes;
  for (auto& d : post_process(out, anchors(range), 0, config().post, config().loss.dir_offset_rad)) {
    // The grid is rounded up to the backbone's multiple: keep what is inside the asked range.
    if (range.contains(d.box.x, d.box.y)) boxes.push_back(d);
  }
  return boxes;
}

namespace {

io::DetectionSet detections_skeleton(const core::BevRange& range) {
  io::DetectionSet set;
  set.coordinates = "learner";
  set.extra["bev_range"] = {
      {"x_min", range.x_min}, {"x_max", range.x_max}, {"y_min", range.y_min}, {"y_max", range.y_max}};
  return set;
}

io::FrameDetections to_frame(const core::Frame& frame, const std::vector<DetectedBox>& boxes) {
  io::FrameDetections fd;
  fd.sequence = frame.sequence;
  fd.index = frame.index;
  for (const auto& d : boxes) {
    io::Detection det;
    det.box = d.box;
    det.score = d.score;
    det.cls = "vehicle";
    fd.boxes.push_back(std::move(det));
  }
  return fd;
}

}  // namespace

namespace {

io::DetectionSet detect_frames_cp_impl(CpDetector& detector, const core::Dataset& dataset,
                                       const std::vector<std::size_t>& indices, const SharingHook& hook,
                                       FeatureSharing* sharing, bool show_progress) {
  const core::BevRange range = dataset.info().bev_range;
  io::DetectionSet set = detections_skeleton(range);
  set.extra["detector"] = {{"model", "cp-attention-fusion"}, {"profile", detector.config().name}};
  set.extra["share"] = sharing ? sharing->sharing().policy : hook ? "hook" : "all";
  if (sharing) set.extra["sharing"] = sharing->options_json();
  Progress progress("detect cp", indices.size(),
                    ProgressOptions{show_progress ? ProgressOptions::Mode::automatic
                                                  : ProgressOptions::Mode::silent});
  std::size_t agents = 0;
  const SharingHook planner = sharing ? sharing->hook() : hook;
  for (std::size_t i : indices) {
    const core::Frame frame = dataset.frame(i);
    agents += frame.agents.size();
    set.frames.push_back(to_frame(frame, detector.detect(frame, range, planner)));
    if (sharing) set.frames.back().extra["sharing"] = sharing->last_record();
    progress.advance();
  }
  progress.finish();
  log().info("cp detection: {} frames, {:.2f} agents per frame", indices.size(),
             indices.empty() ? 0.0 : static_cast<double>(agents) / indices.size());
  return set;
}

}  // namespace

io::DetectionSet detect_frames_cp(CpDetector& detector, const core::Dataset& dataset,
                                  const std::vector<std::size_t>& indices, const SharingHook& hook,
                                  bool show_progress) {
  return detect_frames_cp_impl(detector, dataset, indices, hook, nullptr, show_progress);
}

io::DetectionSet detect_frames_cp(CpDetector& detector, const core::Dataset& dataset,
                                  const std::vector<std::size_t>& indices, FeatureSharing& sharing,
                                  bool show_progress) {
  return detect_frames_cp_impl(detector, dataset, indices, nullptr, &sharing, show_progress);
}

std::vector<DetectedBox> late_fusion(const std::vector<std::vector<DetectedBox>>& per_agent,
                                     const std::vector<Eigen::Isometry3d>& T_learner_from_agent,
                                     const core::BevRange& range, const LateFusionOptions& options) {
  if (per_agent.size() != T_learner_from_agent.size()) {
    throw UsageError("late_fusion: " + std::to_string(per_agent.size()) + " agents' boxes but " +
                     std::to_string(T_learner_from_agent.size()) + " poses");
  }
  std::vector<DetectedBox> all;
  for (std::size_t a = 0; a < per_agent.size(); ++a) {
    for (const auto& d : per_agent[a]) {
      DetectedBox m = d;
      m.box = d.box.transformed(T_learner_from_agent[a]).normalized();
      if (range.contains(m.box.x, m.box.y)) all.push_back(m);
    }
  }
  std::vector<core::Box3D> boxes;
  std::vector<float> scores;
  for (const auto& d : all) {
    boxes.push_back(d.box);
    scores.push_back(d.score);
  }
  core::NmsOptions nms;
  nms.iou_threshold = options.nms_iou;
  nms.max_output = options.max_detections > 0 ? static_cast<std::size_t>(options.max_detections) : 0;
  std::vector<DetectedBox> out;
  for (std::size_t i : core::rotated_nms(boxes, scores, nms)) out.push_back(all[i]);
  return out;
}

io::DetectionSet detect_frames_late(Detector& detector, const core::Dataset& dataset,
                                    const std::vector<std::size_t>& indices, bool show_progress) {
  const core::BevRange range = dataset.info().bev_range;
  io::DetectionSet set = detections_skeleton(range);
  set.extra["detector"] = {{"model", "pointpillars"}, {"profile", detector.config().name}};
  set.extra["share"] = "late";
  LateFusionOptions lo;
  lo.nms_iou = detector.config().post.nms_iou;
  lo.max_detections = detector.config().post.max_detections;
  Progress progress("detect late", indices.size(),
                    ProgressOptions{show_progress ? ProgressOptions::Mode::automatic
                                                  : ProgressOptions::Mode::silent});
  for (std::size_t i : indices) {
    const core::Frame frame = dataset.frame(i);
    const CpInput in = cp_input(frame);
    // Each agent detects on its own grid (the same range around its own sensor).
    const auto per_agent = detector.detect(in.clouds, range);
    set.frames.push_back(to_frame(frame, late_fusion(per_agent, in.T_learner_from_agent, range, lo)));
    progress.advance();
  }
  progress.finish();
  return set;
}

}  // namespace lde::nn
