#include "lde/nn/detector.hpp"

#include "lde/core/error.hpp"
#include "lde/core/progress.hpp"

namespace lde::nn {

Detector::Detector(PointPillars model, torch::Device device)
    : model_(std::move(model)), device_(device) {
  if (!model_) throw UsageError("Detector: no model");
  model_->to(device_);
  model_->eval();
}

Detector Detector::load(const std::filesystem::path& checkpoint, torch::Device device) {
  return Detector(load_checkpoint(checkpoint).model, device);
}

const Anchors& Detector::anchors(const core::BevRange& range) {
  const auto key = std::make_tuple(range.x_min, range.x_max, range.y_min, range.y_max);
  auto it = anchors_.find(key);
  if (it == anchors_.end()) {
    it = anchors_.emplace(key, make_anchors(pillar_grid(range, config()), config())).first;
  }
  return it->second;
}

std::vector<DetectedBox> Detector::detect(const core::PointCloud& cloud, const core::BevRange& range) {
  return detect(std::vector<const core::PointCloud*>{&cloud}, range).at(0);
}

std::vector<std::vector<DetectedBox>> Detector::detect(
    const std::vector<const core::PointCloud*>& clouds, const core::BevRange& range) {
  if (clouds.empty()) return {};
  const BevGrid grid = pillar_grid(range, config());
  std::vector<Pillars> pillars;
  pillars.reserve(clouds.size());
  for (const auto* c : clouds) pillars.push_back(pillarize(*c, grid, config().pillar));
  // No autograd bookkeeping at all (no version counters, no views tracked).
  c10::InferenceMode inference;
  model_->eval();
  const PillarBatch batch = collate(pillars).to(device_);
  const HeadOutput out = model_->forward(batch);
  return post_process(out, anchors(range), config());
}

}  // namespace lde::nn

namespace lde::nn {

io::DetectionSet detect_frames(Detector& detector, const core::Dataset& dataset,
                               const std::vector<std::size_t>& indices, bool show_progress) {
  const core::BevRange range = dataset.info().bev_range;
  io::DetectionSet set;
  set.coordinates = "learner";
  set.extra["detector"] = {{"model", "pointpillars"}, {"profile", detector.config().name}};
  set.extra["bev_range"] = {{"x_min", range.x_min}, {"x_max", range.x_max}, {"y_min", range.y_min}, {"y_max", range.y_max}};
  Progress progress("detect", indices.size(),
                    ProgressOptions{show_progress ? ProgressOptions::Mode::automatic
                                                  : ProgressOptions::Mode::silent});
  for (std::size_t i : indices) {
    const core::Frame frame = dataset.frame(i);
    io::FrameDetections fd;
    fd.sequence = frame.sequence;
    fd.index = frame.index;
    for (const auto& d : detector.detect(frame.learner().cloud, range)) {
      // The grid is rounded up to the backbone's multiple: drop boxes outside the asked range.
      if (!range.contains(d.box.x, d.box.y)) continue;
      io::Detection det;
      det.box = d.box;
      det.score = d.score;
      det.cls = "vehicle";
      fd.boxes.push_back(std::move(det));
    }
    set.frames.push_back(std::move(fd));
    progress.advance();
  }
  progress.finish();
  return set;
}

}  // namespace lde::nn
