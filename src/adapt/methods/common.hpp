#pragma once
// Private to adapt: what several methods share — the cached frames of a split, the target frames
// with a label set as training samples, the detections cache, the CP and self-training labels.

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "lde/adapt/adapt.hpp"
#include "lde/adapt/method.hpp"
#include "lde/core/digest.hpp"
#include "lde/core/log.hpp"
#include "lde/nn/train.hpp"

namespace lde::adapt::detail {

std::string frame_key(const std::string& sequence, int index);

/// A frame's learner cloud and ground truth, read once.
struct CachedFrame {
  std::string sequence;
  int index = 0;
  core::PointCloud cloud;
  std::vector<core::Box3D> gt;
};
std::vector<CachedFrame> cache_frames(const core::Dataset& dataset,
                                      const std::vector<std::size_t>& indices,
                                      const std::string& what, bool show_progress);

/// Frames with labels: a label is a target when it is not flagged `ignore` and its score is ≥ τ;
/// below τ it is ignored (or dropped).
class LabelledFrames : public nn::SampleSource {
 public:
  explicit LabelledFrames(std::vector<CachedFrame> frames);
  std::size_t size() const override { return frames_.size(); }
  nn::TrainSample sample(std::size_t i) const override;
  /// Takes the labels of `set` for these frames (frames absent from the set have no labels).
  /// Returns how many of the set's frames are not among these frames.
  std::size_t set_labels(const LabelSet& set);
  /// The epoch's selection (called between epochs: no loader is running).
  void select(double tau, bool ignore_below);
  /// Labels used as targets / ignored under the current selection.
  std::pair<std::size_t, std::size_t> counts() const;

 private:
  std::vector<CachedFrame> frames_;
  std::map<std::string, std::size_t> by_key_;
  std::vector<std::vector<Label>> labels_;
  double tau_ = 0;
  bool ignore_below_ = true;
};

/// The default fine-tuning data: the target adaptation frames with the run's label set; τ_c from
/// the curriculum when the method follows one (and it is on), else 0.
class TargetFineTuning : public FineTuning {
 public:
  TargetFineTuning(const AdaptMethod& method, const RunContext& run);
  const nn::SampleSource& samples() const override { return frames_; }
  core::BevRange range() const override { return range_; }
  double begin_epoch(const nn::EpochEvent& event) override;
  std::pair<std::size_t, std::size_t> counts() const override { return frames_.counts(); }

 protected:
  LabelledFrames frames_;
  const AdaptOptions& options_;

 private:
  bool curriculum_ = false;
  core::BevRange range_;
};

/// FNV-1a of a JSON document's compact dump (cache keys).
inline std::string json_digest(const nlohmann::json& j) { return core::fnv1a64_hex(j.dump()); }

/// Detections from the cache or computed (and stored).
template <class Compute>
io::DetectionSet cached(const LabelCache* cache, const std::string& kind,
                        const nlohmann::json& what, Compute&& compute) {
  const std::string key = json_digest(what);
  if (cache) {
    if (auto hit = cache->get(kind, key)) {
      log().info("{}: cached ({})", kind, cache->path(kind, key).string());
      return *hit;
    }
  }
  io::DetectionSet set = compute();
  set.extra["cache_key"] = what;
  if (cache) cache->put(kind, key, set);
  return set;
}

/// The learner's source detector's own detections over the request's frames (cached), its
/// identity recorded in provenance["model"]; UsageError naming `method` without --model.
io::DetectionSet learner_detections(const LabelRequest& request, std::string_view method,
                                    const char* needs);

/// ST3D's thresholds on a detector's own predictions: below st_ignore dropped, the band
/// [st_ignore, st_positive) ignored by the assigner, the rest labels.
LabelSet self_training_thresholds(const io::DetectionSet& detections, const LabelOptions& options);

/// Self-training's first labels: the learner's source detector's own predictions through
/// self_training_thresholds (st, st-once).
LabelSet own_prediction_labels(const AdaptMethod& method, const LabelRequest& request);

/// The CP teacher's boxes (score ≥ τ) through the method's sharing policy and, where it applies,
/// the FoV filter (lde, lde-full, cp4adaptation).
LabelSet cp_labels(const AdaptMethod& method, const LabelRequest& request);

nn::PointPillars as_pointpillars(torch::nn::Module* m);

}  // namespace lde::adapt::detail
