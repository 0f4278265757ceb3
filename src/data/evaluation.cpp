#include "lde/data/evaluation.hpp"

#include <fmt/format.h>

#include <cmath>
#include <map>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"

namespace lde::data {

nlohmann::json range_to_json(const core::BevRange& range) {
  return {{"x_min", range.x_min},
          {"x_max", range.x_max},
          {"y_min", range.y_min},
          {"y_max", range.y_max}};
}

io::DetectionSet ground_truth_set(const core::Dataset& dataset,
                                  const std::vector<std::size_t>& indices,
                                  const eval::GroundTruthOptions& options,
                                  const nlohmann::json& provenance) {
  io::DetectionSet set;
  Progress progress("ground truth", indices.size());
  for (std::size_t i : indices) {
    const core::Frame frame = dataset.frame(i);
    progress.advance();
    io::FrameDetections fd;
    fd.sequence = frame.sequence;
    fd.index = frame.index;
    for (const auto& g : eval::learner_ground_truth_objects(frame, options)) {
      io::Detection d;
      d.box = g.box;
      d.cls = std::string(core::to_string(g.cls));
      d.extra = {{"id", g.object_id},
                 {"type", g.type},
                 {"learner_points", g.learner_points},
                 {"max_points", g.max_points}};
      fd.boxes.push_back(std::move(d));
    }
    set.frames.push_back(std::move(fd));
  }
  nlohmann::json rule = provenance;
  rule["min_points"] = options.min_points;
  rule["visible_to"] = std::string(eval::to_string(options.visible_to));
  rule["vehicles_only"] = options.vehicles_only;
  set.extra["ground_truth"] = rule;
  set.extra["bev_range"] = range_to_json(options.range);
  return set;
}

std::optional<core::BevRange> recorded_range(const io::DetectionSet& gt,
                                             const std::string& source) {
  if (!gt.extra.contains("bev_range")) return std::nullopt;
  const auto& j = gt.extra["bev_range"];
  core::BevRange r;
  const char* keys[] = {"x_min", "x_max", "y_min", "y_max"};
  double* dst[] = {&r.x_min, &r.x_max, &r.y_min, &r.y_max};
  for (int k = 0; k < 4; ++k) {
    if (!j.is_object() || !j.contains(keys[k]) || !j[keys[k]].is_number()) {
      throw DataError(source, std::string("bev_range.") + keys[k], "missing or not a number");
    }
    *dst[k] = j[keys[k]].get<double>();
  }
  if (!(r.x_min < r.x_max) || !(r.y_min < r.y_max))
    throw DataError(source, "bev_range", "empty range");
  return r;
}

PairingResult pair_frames(const io::DetectionSet& pred, const std::string& pred_source,
                          const io::DetectionSet& gt, const std::string& gt_source,
                          const PairingOptions& options) {
  PairingResult out;
  std::map<std::pair<std::string, int>, std::size_t> gt_pos;
  for (std::size_t i = 0; i < gt.frames.size(); ++i)
    gt_pos[{gt.frames[i].sequence, gt.frames[i].index}] = i;

  std::vector<eval::EvalFrame>& frames = out.frames;
  frames.resize(gt.frames.size());
  std::vector<char> has_pred(gt.frames.size(), 0);
  bool all_scored = true;
  for (std::size_t i = 0; i < pred.frames.size(); ++i) {
    const auto& pf = pred.frames[i];
    auto it = gt_pos.find({pf.sequence, pf.index});
    if (it == gt_pos.end()) {
      throw DataError(pred_source, fmt::format("frames[{}]", i),
                      fmt::format("frame ({}, {}) is not in the ground truth {}", pf.sequence,
                                  pf.index, gt_source));
    }
    has_pred[it->second] = 1;
    eval::EvalFrame& ef = frames[it->second];
    for (std::size_t k = 0; k < pf.boxes.size(); ++k) {
      const auto& d = pf.boxes[k];
      if (!d.score && !options.scores_optional) {
        throw DataError(
            pred_source, fmt::format("frames[{}].boxes[{}].score", i, k),
            "predictions need a score to be ranked for AP (a label set: lde eval --labels)");
      }
      if (!d.score) all_scored = false;
      if (d.cls != options.cls) {
        ++out.ignored_other_class;
        continue;
      }
      if (options.range && !options.range->contains(d.box.x, d.box.y)) {
        ++out.dropped_out_of_range;
        continue;
      }
      ef.detections.push_back(d.box);
      if (d.score) ef.scores.push_back(*d.score);
    }
  }
  if (!all_scored) {
    for (auto& f : frames) f.scores.clear();
  }
  out.scored = all_scored;
  for (std::size_t i = 0; i < gt.frames.size(); ++i) {
    if (!has_pred[i]) ++out.frames_without_predictions;
    for (const auto& d : gt.frames[i].boxes) {
      if (d.cls != options.cls) {
        ++out.ignored_other_class;
        continue;
      }
      frames[i].gt.push_back(d.box);
    }
  }
  if (out.frames_without_predictions > 0) {
    log().info(
        "{} of {} ground-truth frames have no entry in {}: evaluated as frames without detections",
        out.frames_without_predictions, gt.frames.size(), pred_source);
  }
  if (out.ignored_other_class > 0) {
    log().warn("{} boxes of a class other than '{}' were ignored", out.ignored_other_class,
               options.cls);
  }
  return out;
}

LearnerEvalFrames learner_eval_frames(const io::DetectionSet& predictions,
                                      const core::Dataset& dataset,
                                      const std::vector<std::size_t>& indices,
                                      const eval::GroundTruthOptions& gt) {
  LearnerEvalFrames out;
  out.frames.reserve(indices.size());
  out.sequences.reserve(indices.size());
  for (std::size_t i : indices) {
    const core::Frame f = dataset.frame(i);
    out.sequences.push_back(f.sequence);
    eval::EvalFrame e;
    e.gt = eval::learner_ground_truth(f, gt);
    if (const auto* fd = predictions.find(f.sequence, f.index)) {
      for (const auto& b : fd->boxes) {
        e.detections.push_back(b.box);
        e.scores.push_back(b.score.value_or(1.0));
      }
    }
    out.frames.push_back(std::move(e));
  }
  return out;
}

}  // namespace lde::data
