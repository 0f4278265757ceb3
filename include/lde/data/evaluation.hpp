#pragma once
// Ground truth and predictions made into eval frames, for `lde gt`, `lde eval` and the experiment
// runner: the learner's ground truth of a dataset split as a detections set, the pairing of a
// predictions set with a ground-truth set, and the eval frames of predictions on dataset frames.

#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/io/detections.hpp"

namespace lde::data {

/// The ground truth of every frame of `indices` (docs/evaluation.md visibility rule), one frame
/// per index in that order. Boxes keep `id`, `type`, `learner_points`, `max_points` as extra keys;
/// the set records the rule in "ground_truth" (`provenance` plus min_points, visible_to,
/// vehicles_only) and the range in "bev_range".
[[nodiscard]] io::DetectionSet ground_truth_set(const core::Dataset& dataset,
                                                const std::vector<std::size_t>& indices,
                                                const eval::GroundTruthOptions& options,
                                                const nlohmann::json& provenance);

struct PairingOptions {
  std::string cls = "vehicle";          // the evaluated class (v1 evaluates vehicles)
  std::optional<core::BevRange> range;  // drop predictions whose centre is outside (if set)
  /// A label set (pseudo labels, filtered or not) may come without scores: then every frame's
  /// scores stay empty (eval::label_quality only). Predictions for AP need them (DataError).
  bool scores_optional = false;
};

struct PairingResult {
  std::vector<eval::EvalFrame> frames;         // one per GT frame, in the GT's order
  std::size_t frames_without_predictions = 0;  // GT frames with no entry in the predictions
  std::size_t dropped_out_of_range = 0;        // predictions whose centre is outside the range
  std::size_t ignored_other_class = 0;         // boxes (either side) of another class
  bool scored = true;                          // every prediction has a score
};

/// One eval frame per GT frame, in the GT's order. A GT frame without a prediction entry has no
/// detections; a prediction frame absent from the GT is a DataError naming `pred_source` and the
/// frame; a prediction without a score is a DataError naming its JSON path (unless
/// scores_optional: then, if any box lacks a score, no frame gets scores).
[[nodiscard]] PairingResult pair_frames(const io::DetectionSet& pred,
                                        const std::string& pred_source, const io::DetectionSet& gt,
                                        const std::string& gt_source,
                                        const PairingOptions& options);

struct LearnerEvalFrames {
  std::vector<eval::EvalFrame> frames;  // one per index, in the order of `indices`
  std::vector<std::string> sequences;   // the sequence of each frame (bootstrap clusters)
};

/// The eval frames of `predictions` on the dataset frames `indices`, against each frame's learner
/// ground truth (eval::learner_ground_truth with `gt`; its range is usually the dataset's
/// bev_range). A frame absent from the predictions has no detections; prediction frames not among
/// `indices` are not used. Every predicted box is kept as it is, whatever its class and centre; a
/// box without a score ranks with score 1.
[[nodiscard]] LearnerEvalFrames learner_eval_frames(const io::DetectionSet& predictions,
                                                    const core::Dataset& dataset,
                                                    const std::vector<std::size_t>& indices,
                                                    const eval::GroundTruthOptions& gt);

/// The BEV range recorded in a GT set by `lde gt` ("bev_range"), if any; DataError (naming
/// `source`) if malformed.
[[nodiscard]] std::optional<core::BevRange> recorded_range(const io::DetectionSet& gt,
                                                           const std::string& source);

/// {"x_min", "x_max", "y_min", "y_max"}, as recorded in a GT set.
[[nodiscard]] nlohmann::json range_to_json(const core::BevRange& range);

}  // namespace lde::data
