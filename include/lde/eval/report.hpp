#pragma once
// Evaluation results as JSON (`lde eval --json`, results.json) and as a readable table.

#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>

#include "lde/eval/ap.hpp"

namespace lde::eval {

/// "30" for 0.3: the suffix of the JSON keys ap30, recall30, precision30, tp30.
std::string threshold_key(double iou);

/// The figures of one metric set: n_gt, n_detections and, per IoU threshold t, ap<t>,
/// recall<t>, precision<t>, tp<t>. Undefined values are null.
nlohmann::ordered_json metrics_to_json(const Metrics& m);

/// {"format": "lde-eval", "version": 1, "protocol": {...}, "frames", <metrics of all frames>,
///  "bands": [{"name", "min_m", "max_m" (null = no limit), <metrics>}]}. `protocol` is merged
/// with what the result itself knows (sort mode, thresholds, score threshold, bands).
nlohmann::ordered_json to_json(const EvalResult& r, const nlohmann::ordered_json& protocol = {});

/// A fixed-width table: one row overall and one per band; AP, recall, precision in percent,
/// "n/a" where undefined.
std::string format_table(const EvalResult& r);

/// The quality of a label set (paper Table II, `lde eval --labels`): recall and precision of
/// every label (or those scored >= score_threshold), matched as AP's; no AP.
struct LabelQualityResult {
  std::size_t n_frames = 0;
  std::optional<double> score_threshold;
  bool scored = true;  // labels ranked by score; false: in file order (no scores)
  Metrics overall;
};
[[nodiscard]] LabelQualityResult evaluate_labels(std::span<const EvalFrame> frames,
                                                 std::optional<double> score_threshold = std::nullopt,
                                                 bool scored = true);

/// {"format": "lde-label-quality", "version": 1, "protocol": {..., "label_quality"}, "frames",
///  "score_threshold", n_gt, n_detections, recall<t>, precision<t>, tp<t>, n_counted}
/// (docs/formats.md); `protocol` is merged in.
nlohmann::ordered_json to_json(const LabelQualityResult& r, const nlohmann::ordered_json& protocol = {});

/// The terminal summary: counts, then recall and precision per IoU threshold.
std::string format_label_quality(const LabelQualityResult& r);

}  // namespace lde::eval
