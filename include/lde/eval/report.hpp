#pragma once
// Evaluation results as JSON (`lde eval --json`, results.json) and as a readable table.

#include <nlohmann/json.hpp>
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

}  // namespace lde::eval
