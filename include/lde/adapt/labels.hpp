#pragma once
// Pseudo labels: what every adaptation method trains on (docs/methods.md), how each method makes
// them, and a content-addressed cache so that another method, schedule or learning rate does not
// recompute the CP detections they come from.
//
// On disk a label set is a detections file (io/detections.hpp) whose boxes carry two more keys,
// "weight" (loss weight of the box's positive anchors) and "ignore" (no class loss around it),
// and whose top level holds "provenance": the method, the models' checksums, data, split, frames
// and options that produced it.

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lde/comm/sharing.hpp"
#include "lde/core/box.hpp"
#include "lde/core/dataset.hpp"
#include "lde/data/label_filter.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/io/detections.hpp"
#include "lde/labels/cpd.hpp"
#include "lde/labels/dota.hpp"

namespace lde::nn {
class Detector;
}

namespace lde::adapt {

class AdaptMethod;

inline constexpr int kLabelFormatVersion = 1;

struct Label {
  core::Box3D box;      // learner sensor frame
  float score = 1.0f;   // confidence (1 for ground truth)
  float weight = 1.0f;  // loss weight of its positive anchors (CPD's CSS, DOtA's quality)
  bool ignore = false;  // anchors around it get no class loss and it is no regression target
};

struct FrameLabels {
  std::string sequence;
  int index = 0;
  std::vector<Label> labels;
};

struct LabelSet {
  std::vector<FrameLabels> frames;
  nlohmann::json provenance = nlohmann::json::object();
  /// The frame with this key, or nullptr.
  const FrameLabels* find(const std::string& sequence, int index) const;
  std::size_t size() const;  // labels over all frames
};

/// A detections set as labels: score (1 when absent), "weight" (default 1) and "ignore" (default
/// false) per box; DataError names `source` and the JSON path of a bad value.
LabelSet labels_from_detections(const io::DetectionSet& set, const std::string& source);
io::DetectionSet to_detections(const LabelSet& labels);
/// Reads a label file; DataError when it is not one (no provenance) or has a bad field.
LabelSet read_label_set(const std::filesystem::path& path);
/// Writes atomically.
void write_label_set(const LabelSet& labels, const std::filesystem::path& path);

// ---------------------------------------------------------------------------------------------
// Making labels

struct LabelOptions {
  // CP labels (lde, lde-full, cp4adaptation)
  std::string sharing;  // planner policy; empty: the method's (lde greedy, lde-full all,
                        //   cp4adaptation where2comm); `random` is Table III's "Adapt FS ✗"
  double budget_ms = comm::SharingOptions{}.budget_ms;  // T, paper §V-A (the planner's default)
  int cell = 4;                                         // sharing cell a_h = a_w (docs/sharing.md)
  std::uint64_t share_seed = 0;                         // random policy
  std::uint64_t fading_seed = 0;                        // Rayleigh fading
  double score_threshold =
      0.25;  // τ: CP boxes below it are no labels (paper §V-A, docs/methods.md#lde)
  std::optional<bool>
      fov_filter;  // unset: the method's (on for lde/lde-full, off for cp4adaptation)
  data::LabelFilterOptions filter;  // docs/fov_filter.md defaults
  // Self-training (st): ST3D-style thresholds on the learner's own predictions (docs/methods.md)
  double st_positive = 0.6;  // score ≥ this: a label
  double st_ignore = 0.2;    // score in [st_ignore, st_positive): ignored by the assigner
  // Ground truth (upper-bound): the learner's own (docs/evaluation.md)
  int gt_min_points = 1;
  // CPD and DOtA (labels/cpd.hpp, labels/dota.hpp; their papers' published values by default)
  labels::CpdOptions cpd;
  labels::DotaOptions dota;
};

/// Throws ConfigError naming the option of a bad value.
void validate(const LabelOptions& options);

/// What labels are made from. `model` (the learner's source-trained PointPillars) is needed by st;
/// `cp_model` by the CP methods.
struct LabelInputs {
  const core::Dataset* dataset = nullptr;
  std::string data_name;  // the --data spec, recorded and hashed
  std::string split = "train";
  std::size_t limit = 0;  // first N frames of the split (0: all)
  std::filesystem::path model;
  std::filesystem::path cp_model;
  torch::Device device = torch::kCPU;
  bool show_progress = true;
};

/// A directory of cached detections and label sets, each under the hash of what made it.
/// Writes are atomic, so a killed run never leaves an entry that reads as complete.
class LabelCache {
 public:
  explicit LabelCache(std::filesystem::path dir) : dir_(std::move(dir)) {}
  std::optional<io::DetectionSet> get(const std::string& kind, const std::string& key) const;
  void put(const std::string& kind, const std::string& key, const io::DetectionSet& set) const;
  std::filesystem::path path(const std::string& kind, const std::string& key) const;
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
};

/// The labels `method` trains on for the frames of `inputs` (docs/methods.md: each method's
/// AdaptMethod::make_labels), with the provenance that names everything that produced them. The
/// expensive detections are taken from / stored in `cache` when given. UsageError for a method that
/// has no label set of its own (pretrained, adabn, sn) or a missing model.
LabelSet make_labels(const AdaptMethod& method, const LabelInputs& inputs,
                     const LabelOptions& options, const LabelCache* cache = nullptr);

/// The label set a run trains on, shared by `lde adapt` and the experiment runner: read from
/// `file` when given (checked against the data and split), else made by make_labels through
/// `cache`. std::nullopt for a method without target labels.
struct ResolveLabels {
  std::filesystem::path file;  // a label file made by `lde labels` (empty: make them)
  const LabelCache* cache = nullptr;
};
std::optional<LabelSet> resolve_labels(const AdaptMethod& method, const LabelInputs& inputs,
                                       const LabelOptions& options, const ResolveLabels& how);

/// Self-training labels from a detector's predictions over `indices` (also used when st
/// regenerates its labels during adaptation).
LabelSet self_training_labels(nn::Detector& detector, const core::Dataset& dataset,
                              const std::vector<std::size_t>& indices, const LabelOptions& options,
                              bool show_progress = true);

/// Checks that `labels` were made for this data and split (provenance), DataError naming `source`
/// otherwise.
void check_labels_match(const LabelSet& labels, const std::string& source,
                        const std::string& data_name, const std::string& split);

/// Recall/precision of a label set against the learner's ground truth of the same frames
/// (paper Table II; every label counts, ignored ones excluded).
nlohmann::ordered_json label_quality_json(const LabelSet& labels, const core::Dataset& dataset,
                                          const std::vector<std::size_t>& indices);

}  // namespace lde::adapt
