#pragma once
// Average precision and label recall/precision (docs/evaluation.md), the protocol of OpenCOOD's
// opencood/utils/eval_utils.py (caluclate_tp_fp, calculate_ap, voc_ap) on BEV rotated IoU.
// docs/evaluation.md describes it in words.
//
//  - Per frame, detections in descending score order are matched greedily: each takes the
//    not-yet-matched ground truth of highest BEV IoU; TP if that IoU >= the threshold, else FP
//    (also FP when every ground truth is taken). Each ground truth is matched at most once.
//  - The TP/FP flags of all frames are ranked by score over the whole set (global sort, default)
//    or concatenated frame by frame without re-sorting (`per_frame_sort`, OpenCOOD's original).
//    Ties in score keep frame order, then in-frame order (stable sorts).
//  - AP is VOC all-point interpolation (voc_ap): recall r_k = TP_k / n_gt, precision
//    p_k = TP_k / k; with r_0 = 0, p_0 = 0 and a final (1, 0), the precision envelope is made
//    non-increasing from the right and AP = Σ (r_k − r_{k−1}) · envelope_k over recall changes.
//  - No ground truth: AP, recall undefined (nullopt, reported as null / "n/a"), never 0.
//    Ground truth but no detections: AP = 0, recall = 0, precision undefined.

#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "lde/core/box.hpp"

namespace lde::eval {

/// One frame: ground truth and detections (or labels), both in the learner's sensor frame.
struct EvalFrame {
  std::vector<core::Box3D> gt;
  std::vector<core::Box3D> detections;
  /// One per detection, any finite value (higher = more confident). May be empty for a label
  /// set without scores (label_quality only; matching then follows the input order).
  std::vector<double> scores;
};

/// A distance band [min_m, max_m) of BEV distance from the learner sensor to a box centre.
struct DistanceBand {
  double min_m = 0;
  double max_m = 0;  // +inf for the last band
  std::string name;  // "0-30m"
  bool contains(const core::Box3D& b) const;
};

/// 0–30, 30–50, 50+ m: the bands DAIR-V2X reports (docs/evaluation.md#distance-bands).
std::vector<DistanceBand> default_bands();

struct EvalOptions {
  std::vector<double> iou_thresholds{0.3, 0.5, 0.7};  // BEV rotated IoU, as OpenCOOD
  bool per_frame_sort = false;  // true: OpenCOOD's original per-frame order (docs/evaluation.md)
  std::vector<DistanceBand> bands = default_bands();  // also evaluated per band; empty: none
  /// Recall/precision count only detections with score >= this; unset: every detection counts
  /// (the label-quality metric of the paper's Table II). AP always uses every detection.
  std::optional<double> score_threshold;
};

/// Figures at one IoU threshold.
struct ThresholdResult {
  double iou_threshold = 0;
  std::optional<double> ap;         // nullopt without ground truth
  std::optional<double> recall;     // tp / n_gt (nullopt without ground truth)
  std::optional<double> precision;  // tp / n_counted (nullopt without counted detections)
  std::size_t tp = 0;               // true positives among the counted detections
  std::size_t n_counted = 0;        // detections counted for recall/precision
};

struct Metrics {
  std::size_t n_gt = 0;
  std::size_t n_detections = 0;
  std::vector<ThresholdResult> thresholds;  // in the order of EvalOptions::iou_thresholds
  /// The result at `iou` (within 1e-9), or nullptr.
  const ThresholdResult* find(double iou) const;
};

struct BandMetrics {
  DistanceBand band;
  Metrics metrics;
};

struct EvalResult {
  std::size_t n_frames = 0;
  bool per_frame_sort = false;
  std::optional<double> score_threshold;
  Metrics overall;
  std::vector<BandMetrics> bands;
};

/// Throws ConfigError naming the field for thresholds outside (0, 1], bands with min >= max or
/// min < 0, a non-finite score threshold.
void validate(const EvalOptions& options);

/// AP (and recall/precision) of `frames`, overall and per band. Throws DataError (path
/// "frames[i]") when scores are missing, of the wrong count, or not finite.
[[nodiscard]] EvalResult evaluate(std::span<const EvalFrame> frames,
                                  const EvalOptions& options = {});

/// Recall/precision of a label set (paper Table II): every label counts (or those with
/// score >= score_threshold); the matching is the same as AP's. Scores may be absent.
[[nodiscard]] Metrics label_quality(std::span<const EvalFrame> frames,
                                    const std::vector<double>& iou_thresholds = {0.3, 0.5},
                                    std::optional<double> score_threshold = std::nullopt);

/// Greedy matching of one frame at one IoU threshold (OpenCOOD caluclate_tp_fp): `iou` is the
/// row-major detection × ground-truth BEV IoU matrix, `order` the detections in rank order; the
/// TP flag of each detection in that order.
std::vector<char> greedy_match(const std::vector<double>& iou, std::size_t n_gt,
                               const std::vector<std::size_t>& order, double threshold);

/// VOC all-point interpolated AP (OpenCOOD voc_ap) of a recall/precision curve, in rank order.
double voc_ap(std::span<const double> recall, std::span<const double> precision);

/// AP from TP flags in rank order (1 = TP, 0 = FP) and the ground-truth count (calculate_ap);
/// nullopt when n_gt == 0.
std::optional<double> average_precision(std::span<const char> tp_in_rank_order, std::size_t n_gt);

}  // namespace lde::eval
