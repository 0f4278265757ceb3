#pragma once
// Shared by `lde gt` and `lde eval`: the learner's ground truth of a dataset split as a
// detections set, and the pairing of predictions with ground truth into eval frames.

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/io/detections.hpp"

namespace lde::cli {

/// The ground truth of every frame of `indices` (DESIGN §11 visibility rule). Boxes keep
/// `id`, `type`, `learner_points`, `max_points` as extra keys; the set records the rule in
/// "ground_truth" and the range in "bev_range".
io::DetectionSet ground_truth_set(const core::Dataset& dataset,
                                  const std::vector<std::size_t>& indices,
                                  const eval::GroundTruthOptions& options,
                                  const nlohmann::json& provenance);

struct PairingStats {
  std::size_t frames_without_predictions = 0;  // GT frames with no entry in the predictions
  std::size_t dropped_out_of_range = 0;        // predictions whose centre is outside bev_range
  std::size_t ignored_other_class = 0;         // boxes (either side) of another class
  bool scored = true;                          // every prediction has a score
};

struct PairingOptions {
  std::string cls = "vehicle";          // the evaluated class (DESIGN §3: v1 evaluates vehicles)
  std::optional<core::BevRange> range;  // drop predictions whose centre is outside (if set)
  /// A label set (pseudo labels, filtered or not) may come without scores: then every frame's
  /// scores stay empty (eval::label_quality only). Predictions for AP need them (DataError).
  bool scores_optional = false;
};

/// One eval frame per GT frame, in the GT's order. A GT frame without a prediction entry has no
/// detections; a prediction frame absent from the GT is a DataError naming `pred_source` and the
/// frame; a prediction without a score is a DataError naming its JSON path (unless
/// scores_optional: then, if any box lacks a score, no frame gets scores).
std::vector<eval::EvalFrame> pair_frames(const io::DetectionSet& pred,
                                         const std::string& pred_source, const io::DetectionSet& gt,
                                         const std::string& gt_source,
                                         const PairingOptions& options, PairingStats& stats);

/// The BEV range recorded in a GT set by `lde gt` ("bev_range"), if any; DataError if malformed.
std::optional<core::BevRange> recorded_range(const io::DetectionSet& gt, const std::string& source);

nlohmann::json range_to_json(const core::BevRange& r);

}  // namespace lde::cli
