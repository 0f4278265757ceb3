#pragma once
// The FoV filter (labels/fov_filter.hpp) over a whole label set: each frame's labels paired with
// that frame's learner cloud from a dataset split. Used by `lde filter`, `lde labels` and the
// experiment runner.

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "lde/core/dataset.hpp"
#include "lde/io/detections.hpp"
#include "lde/labels/fov_filter.hpp"

namespace lde::data {

struct LabelFilterOptions {
  labels::FovFilterOptions fov;   // the rules and their parameters (sensor fields per frame)
  double min_score = 0.0;         // labels below it are dropped first (lde: τ = 0.25); 0: none
  std::optional<double> range_m;  // replaces the learner LidarSpec's range
  bool beam_gap_auto = false;     // beam_gap_deg from each frame's learner LidarSpec
  bool show_progress = true;
};

/// Validates the options; ConfigError names the option.
void validate(const LabelFilterOptions& options);
/// The options as recorded in the output file ("fov_filter.options").
nlohmann::ordered_json to_json(const LabelFilterOptions& options);

struct LabelFilterResult {
  io::DetectionSet labels;  // the survivors (original, unshrunken boxes, extra keys kept), with
                            //   extra["fov_filter"] = {options, counts, ...}
  labels::FovFilterCounts counts;
  std::size_t frames_filtered = 0;
  std::size_t frames_without_labels = 0;  // frames of `indices` absent from the label set
  std::size_t frames_not_filtered = 0;    // frames of the label set not among `indices` (dropped)
  std::size_t below_min_score = 0;
  std::size_t rays_blocked_box = 0, rays_blocked_point = 0, points_non_finite = 0;
};

/// Filters `labels` (learner coordinates) on the frames `indices` of `dataset`. `labels_name` and
/// `data_name` name the two inputs in errors (DataError with the JSON path of the bad field) and
/// in the record written into the result.
LabelFilterResult filter_label_set(const io::DetectionSet& labels, const core::Dataset& dataset,
                                   const std::vector<std::size_t>& indices,
                                   const LabelFilterOptions& options,
                                   const std::string& labels_name, const std::string& data_name);

}  // namespace lde::data
