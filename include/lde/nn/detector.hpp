#pragma once
// Inference with a trained PointPillars: clouds in, boxes out (learner sensor frame).

#include <filesystem>
#include <map>
#include <memory>
#include <vector>

#include <torch/torch.h>

#include "lde/core/dataset.hpp"
#include "lde/core/frame.hpp"
#include "lde/io/detections.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/pointpillars.hpp"

namespace lde::nn {

/// A model in eval mode on a device, with its anchors cached per grid.
class Detector {
 public:
  /// Wraps a model (moved to `device`, eval mode).
  Detector(PointPillars model, torch::Device device = torch::kCPU);
  /// Loads a checkpoint (see load_checkpoint).
  static Detector load(const std::filesystem::path& checkpoint, torch::Device device = torch::kCPU);

  /// Boxes for one cloud (N×4, sensor frame) on the grid covering `range`.
  std::vector<DetectedBox> detect(const core::PointCloud& cloud, const core::BevRange& range);
  /// Several clouds at once (one forward pass).
  std::vector<std::vector<DetectedBox>> detect(const std::vector<const core::PointCloud*>& clouds,
                                               const core::BevRange& range);

  const DetectorConfig& config() const { return model_->config(); }
  PointPillars& model() { return model_; }
  /// Anchors of the output grid for `range` (cached).
  const Anchors& anchors(const core::BevRange& range);

 private:
  PointPillars model_;
  torch::Device device_;
  std::map<std::tuple<double, double, double, double>, Anchors> anchors_;
};

/// Runs the detector on the learner cloud of each frame `indices` of `dataset` (detection range =
/// the dataset's BEV range) and returns the boxes as a detections set (learner frame, scores),
/// with the model's profile recorded. Shows progress.
io::DetectionSet detect_frames(Detector& detector, const core::Dataset& dataset,
                               const std::vector<std::size_t>& indices, bool show_progress = true);

}  // namespace lde::nn
