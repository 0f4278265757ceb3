#pragma once
// DOtA pseudo labels (Xia et al., "Learning to Detect Objects from Multi-Agent LiDAR Scans without
// Manual Labels", arXiv 2503.08421, 2025; code github.com/xmuqimingxia/DOtAv2, tools/MBE.py and
// tools/box_score_for_mbe.py), simplified as docs/methods.md says:
//
//   initial labels = the connected agents' own broadcast boxes (exact: kept, quality 1) plus the
//   learner's preliminary detections with score ≥ 0.2 that do not overlap a broadcast box;
//   multi-scale bounding-box encoding (MBE) of each detection over every agent's scan (all in the
//   learner frame, ground removed): N_s = points inside the box scaled by s ∈ {1.5, 1.2, 1.0, 0.8,
//   0.5} (centre and yaw kept), and per agent
//     outer = ((N_1.5 − N_1.2)/N_1.2 + (N_1.2 − N_1.0)/N_1.0) / 2   — few points just outside: an
//             isolated object, not part of a wall or a bush;
//     inner = ((N_1.0 − N_0.8)/N_1.0 + (N_0.8 − N_0.5)/N_0.8) / 2   — points on the shell, not in
//     the
//             core: a LiDAR sees an object's surface;
//   averaged over the agents that see the box (N_1.0 > 0) with weights ∝ their distance to it (as
//   MBE.py's classify_state); kept if outer < 0.1 and inner > 0.7 (MBE.py);
//   quality (box_score_for_mbe.py) = mean over the BEV convex-hull vertices of all agents' points
//   inside the box of max(|x|/(l/2), |y|/(w/2)) in box coordinates: 1 when the points reach the
//   box's edges, small when the box is too large for them. It weights the loss.
// Where ours differs (docs/methods.md): DOtA's inner ratio uses convex-hull vertex counts (and the
// released MBE.py computes it from the outer ratios by mistake, so nothing could pass); we use
// point counts, as docs/methods.md says. One frame, not DOtA's ±25-frame accumulation.

#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"
#include "lde/labels/cpd.hpp"  // GroundOptions, fit_ground_plane

namespace lde::labels {

/// The MBE scales, largest first (MBE.py scale_var).
inline constexpr std::array<double, 5> kMbeScales = {1.5, 1.2, 1.0, 0.8, 0.5};

/// One agent's scan in the learner's sensor frame, ground removed.
struct DotaScan {
  std::vector<Eigen::Vector3f> points;               // learner frame, m
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  // the agent's sensor, learner frame, m
  int agent_id = 0;
};

enum class AgentWeighting : std::uint8_t {
  distance,          // w_k ∝ distance from agent k to the box (MBE.py classify_state)
  inverse_distance,  // w_k ∝ 1/distance
  uniform,
};

struct DotaOptions {
  GroundOptions ground;  // ground removal per scan (MBE.py: RANSAC plane, 0.2 m)
  bool remove_ground = true;
  double detection_score_threshold = 0.2;  // preliminary detections kept from here: DOtA
                                           // point_pillar_intermediate_fusion yaml score_threshold
  double overlap_iou = 0.15;  // a detection with BEV IoU above this with a broadcast box is the
                              // same object: OpenCOOD/DOtA nms_thresh 0.15
  double max_outer = 0.1;     // MBE.py classify_state: c1 < 0.1
  double min_inner = 0.7;     // MBE.py classify_state: c2 > 0.7
  AgentWeighting weighting = AgentWeighting::distance;  // MBE.py
  bool mbe_filter = true;                               // false: every detection kept (ablation)
};

/// Throws ConfigError naming the field of a bad value.
void validate(const DotaOptions& options);

/// Point counts N_s of one agent's scan inside `box` scaled by each of kMbeScales (boundary
/// included). Nested by construction: counts[0] ≥ counts[1] ≥ … ≥ counts[4].
[[nodiscard]] std::array<std::uint32_t, 5> multi_scale_counts(
    const core::Box3D& box, std::span<const Eigen::Vector3f> points);

/// The two MBE ratios of one agent's counts (NaN when the agent sees no point in the box).
struct MbeRatios {
  double outer = 0;
  double inner = 0;
};
[[nodiscard]] MbeRatios mbe_ratios(const std::array<std::uint32_t, 5>& counts);

/// MBE quality score of `box` (box_score_for_mbe.py), from the union of the scans' points inside
/// it; 0 when fewer than one point.
[[nodiscard]] double mbe_quality(const core::Box3D& box, std::span<const DotaScan> scans);

enum class DotaSource : std::uint8_t { broadcast, detection };

struct DotaLabel {
  core::Box3D box;
  DotaSource source = DotaSource::detection;
  double detector_score = 1;    // 1 for broadcast boxes
  double outer = 0, inner = 0;  // weighted MBE ratios (0 for broadcast boxes)
  int agents_seeing = 0;        // agents with N_1.0 > 0
  bool kept = true;             // passed MBE (broadcast boxes: always)
  double quality = 1;           // loss weight (box_score_for_mbe.py); 1 for broadcast boxes
};

/// Broadcast boxes first (input order), then the detections (input order, those above the score
/// threshold and not duplicating a broadcast box), each with its MBE verdict. Rejected detections
/// are returned with kept = false (DOtA keeps them apart as "noise" labels: train on `kept` ones,
/// and ignore the others). Throws DataError (`agent_boxes[i]`, `detections[i]`) for non-finite
/// boxes or sizes not > 0, and when `scores` and `detections` differ in length.
[[nodiscard]] std::vector<DotaLabel> dota_pseudo_labels(std::span<const core::Box3D> agent_boxes,
                                                        std::span<const core::Box3D> detections,
                                                        std::span<const float> detection_scores,
                                                        std::span<const DotaScan> scans,
                                                        const DotaOptions& options = {});

// --- Building the inputs from a Frame (agents[0] is the learner) ------------------------------

/// The agent's cloud in the learner's sensor frame (T_learner_from_agent =
/// T_world_from_learner⁻¹ · T_world_from_agent), non-finite points dropped, ground removed in the
/// agent's own frame when `options.remove_ground`.
[[nodiscard]] DotaScan scan_in_learner_frame(const core::AgentFrame& agent,
                                             const Eigen::Isometry3d& T_world_from_learner,
                                             const DotaOptions& options = {});
/// Every agent's scan (the learner's included) in the learner frame.
[[nodiscard]] std::vector<DotaScan> learner_frame_scans(const core::Frame& frame,
                                                        const DotaOptions& options = {});
/// The own boxes broadcast by the other agents (agents[1..] with a box), in the learner frame.
[[nodiscard]] std::vector<core::Box3D> broadcast_boxes(const core::Frame& frame);

}  // namespace lde::labels
