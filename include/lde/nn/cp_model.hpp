#pragma once
// The collaborative-perception model (docs/detector.md, paper §IV-A/B), OpenCOOD-style intermediate
// fusion on PointPillars:
//
//   every agent i:  cloud_i ──pillarize──► Φ_Enc (shared weights) ──► F_i   (own grid)
//                   D_i = Φ_Util(F_i) = max over anchors σ(cls(Φ_Dec(fusion.single(F_i))))
//                   F_i, D_i ──project_to_learner(T_learner_from_agent)──► learner grid
//   sharing hook:   S_i = keep mask per agent (comm's planner; `all` = every covered cell)
//   learner:        F_fuse = AttentionFusion(F, valid ∧ S) ──► Φ_Dec ──► boxes (learner frame)
//
// Φ_Util runs the decoder on the single-agent path through the fusion, which is what the fused
// model sees of an agent alone (the same block the decoder is trained behind); with a fresh fusion
// (identity) it is exactly the single-agent detector's confidence.
//
// The sharing hook sits between encode() and fuse(): encode() returns every agent's projected
// features, validity and utility maps on the learner's grid (AgentMaps), the caller decides the
// keep masks (torch-free comm planner on the utility maps), fuse() fuses what was kept.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

#include <Eigen/Geometry>

#include "lde/core/dataset.hpp"
#include "lde/core/frame.hpp"
#include "lde/io/detections.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/fusion.hpp"
#include "lde/nn/pointpillars.hpp"
#include "lde/nn/projection.hpp"

namespace lde::nn {

/// One frame's agents as the CP model takes them. agent 0 = the learner.
struct CpInput {
  std::vector<const core::PointCloud*> clouds;          // each in its agent's sensor frame
  std::vector<Eigen::Isometry3d> T_learner_from_agent;  // [0] = identity
  std::vector<int> agent_ids;                           // for the sharing planner and messages
};

/// The frame's agents with T_learner_from_agent = T_world_from_learner⁻¹·T_world_from_sensor.
/// Throws DataError for a frame without agents. The clouds point into `frame`.
CpInput cp_input(const core::Frame& frame);

/// What the agents computed, on the learner's output grid: the sharing planner's input.
struct AgentMaps {
  torch::Tensor features;  // N×C×H'×W' float32: F_i warped to the learner grid (row 0: F_ego)
  torch::Tensor valid;     // N×H'×W' bool: agent i's grid covers the learner's cell (row 0 all true)
  torch::Tensor utility;   // N×H'×W' float32 in [0,1]: D_i warped (0 where not valid); undefined
                           //   when encode() was asked for no utility
  BevGrid grid;            // the learner's output grid (pillar grid / backbone stride)
  std::vector<int> agent_ids;
  std::int64_t agents() const { return features.size(0); }
};

/// Intermediate-fusion PointPillars: "detector" (vfe, backbone_2d, dense_head, as PointPillars,
/// so a single-agent checkpoint's weights load into it) + "fusion".
class CooperativeModelImpl : public torch::nn::Module {
 public:
  CooperativeModelImpl(const DetectorConfig& config, const FusionOptions& fusion);
  /// Starts from a single-agent detector (its weights are shared, not copied) and a fresh fusion.
  CooperativeModelImpl(PointPillars detector, const FusionOptions& fusion);

  /// Pillarizes every agent of every frame on the grid covering `range` (each in its own frame),
  /// encodes them in one pass, computes the utility maps (when `with_utility`; without gradient)
  /// and projects everything into the learner's grid.
  std::vector<AgentMaps> encode(const std::vector<CpInput>& frames, const core::BevRange& range,
                                bool with_utility = true);
  /// The same from pillars made already (every agent of every frame, in order, on
  /// pillar_grid(range, config())), with each frame's poses T_learner_from_agent (one per agent,
  /// [0] the learner) and agent ids (may be empty).
  std::vector<AgentMaps> encode_pillars(const std::vector<Pillars>& pillars,
                                        const std::vector<std::vector<Eigen::Isometry3d>>& poses,
                                        const std::vector<std::vector<int>>& agent_ids,
                                        const core::BevRange& range, bool with_utility = true);

  /// Fusion + decoder for each frame, one decoder pass. `keep[b]`: N_b×H'×W' bool sharing masks S_i
  /// (row 0 ignored: the learner is always present); an undefined tensor (or empty `keep`) shares
  /// every covered cell. Agent i is fused where valid ∧ keep.
  HeadOutput fuse(const std::vector<AgentMaps>& maps, const std::vector<torch::Tensor>& keep = {});

  /// Φ_Util of B×C×H'×W' features on their own grid: B×H'×W' in [0, 1].
  torch::Tensor utility(const torch::Tensor& features);

  const DetectorConfig& config() const { return detector->config(); }
  const FusionOptions& fusion_options() const { return fusion->options(); }

  PointPillars detector{nullptr};
  AttentionFusion fusion{nullptr};
};
TORCH_MODULE(CooperativeModel);

// ---------------------------------------------------------------------------------------------
// Checkpoints of the CP model (same archive layout and atomic write as PointPillars checkpoints,
// kind "lde-cp", plus the fusion options).

void save_cp_checkpoint(const std::filesystem::path& path, CooperativeModel& model,
                        torch::optim::Adam* optimizer = nullptr, const TrainState* state = nullptr);

struct LoadedCpCheckpoint {
  DetectorConfig config;
  FusionOptions fusion;
  CooperativeModel model{nullptr};  // CPU, eval mode
  std::optional<TrainState> state;
};

/// Throws IoError when unreadable, DataError (path, field) when corrupt, of another kind or
/// version, or of another architecture than `expected` (when given).
LoadedCpCheckpoint load_cp_checkpoint(const std::filesystem::path& path,
                                      const DetectorConfig* expected = nullptr);

/// "lde-cp", "lde-pointpillars", ... (the archive's kind); throws like load_cp_checkpoint.
std::string checkpoint_kind(const std::filesystem::path& path);

// ---------------------------------------------------------------------------------------------
// Inference

/// Chooses the keep masks S_i of a frame from its maps (N×H'×W' bool, row 0 ignored); the
/// feature-sharing planner plugs in here (lde/nn/cp_sharing.hpp). It may replace the CAVs'
/// features by what went over the wire (e.g. fp16-decoded). Null = share everything (`--share all`).
using SharingHook = std::function<torch::Tensor(const core::Frame& frame, AgentMaps& maps)>;

/// A CP model in eval mode on a device with its anchors cached.
class CpDetector {
 public:
  CpDetector(CooperativeModel model, torch::Device device = torch::kCPU);
  static CpDetector load(const std::filesystem::path& checkpoint, torch::Device device = torch::kCPU);

  /// Boxes of one frame (learner frame, within `range`), fusing what `hook` keeps.
  std::vector<DetectedBox> detect(const core::Frame& frame, const core::BevRange& range,
                                  const SharingHook& hook = nullptr);

  CooperativeModel& model() { return model_; }
  const DetectorConfig& config() const { return model_->config(); }
  const Anchors& anchors(const core::BevRange& range);

 private:
  CooperativeModel model_;
  torch::Device device_;
  std::optional<std::pair<core::BevRange, Anchors>> anchors_;
};

/// Runs `detector` on frames `indices` of `dataset` (range = the dataset's BEV range) and returns
/// the boxes (learner frame) as a detections set, with "share" and the model recorded. Progress.
io::DetectionSet detect_frames_cp(CpDetector& detector, const core::Dataset& dataset,
                                  const std::vector<std::size_t>& indices,
                                  const SharingHook& hook = nullptr, bool show_progress = true);

class FeatureSharing;  // lde/nn/cp_sharing.hpp
/// The same with the feature-sharing planner: every frame's accounting goes into that frame's
/// "sharing" key and the options into the set's "sharing" key.
io::DetectionSet detect_frames_cp(CpDetector& detector, const core::Dataset& dataset,
                                  const std::vector<std::size_t>& indices, FeatureSharing& sharing,
                                  bool show_progress = true);

// ---------------------------------------------------------------------------------------------
// Late fusion (reference): every agent runs the single-agent detector on its own cloud, the boxes
// move to the learner's frame and one rotated NMS merges them.

struct LateFusionOptions {
  double nms_iou = 0.15;     // rotated BEV NMS IoU (OpenCOOD late fusion uses the model's NMS)
  int max_detections = 100;  // per frame after NMS (as PostOptions::max_detections)
};

/// Merges per-agent detections (each in its agent's sensor frame) into the learner's frame:
/// transformed boxes, NMS, kept if their centre is inside `range`. Highest score first.
std::vector<DetectedBox> late_fusion(const std::vector<std::vector<DetectedBox>>& per_agent,
                                     const std::vector<Eigen::Isometry3d>& T_learner_from_agent,
                                     const core::BevRange& range, const LateFusionOptions& options);

/// Late fusion over dataset frames with a single-agent `detector` (NMS settings from its profile).
io::DetectionSet detect_frames_late(Detector& detector, const core::Dataset& dataset,
                                    const std::vector<std::size_t>& indices, bool show_progress = true);

}  // namespace lde::nn
