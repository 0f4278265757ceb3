#include "common.hpp"

#include <cmath>
#include <limits>

#include "lde/comm/channel.hpp"
#include "lde/comm/sharing.hpp"
#include "lde/core/error.hpp"
#include "lde/core/progress.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/nn/cp_model.hpp"
#include "lde/nn/cp_sharing.hpp"
#include "lde/nn/detector.hpp"

namespace lde::adapt::detail {

std::string frame_key(const std::string& sequence, int index) {
  return sequence + "/" + std::to_string(index);
}

std::vector<CachedFrame> cache_frames(const core::Dataset& dataset,
                                      const std::vector<std::size_t>& indices,
                                      const std::string& what, bool show_progress) {
  eval::GroundTruthOptions gt;
  gt.range = dataset.info().bev_range;
  std::vector<CachedFrame> out;
  out.reserve(indices.size());
  Progress progress("reading " + what, indices.size(),
                    ProgressOptions{show_progress ? ProgressOptions::Mode::automatic
                                                  : ProgressOptions::Mode::silent});
  for (const std::size_t i : indices) {
    const core::Frame f = dataset.frame(i);
    if (f.agents.empty())
      throw DataError(dataset.info().name, frame_key(f.sequence, f.index), "frame has no learner");
    out.push_back({f.sequence, f.index, f.learner().cloud, eval::learner_ground_truth(f, gt)});
    progress.advance();
  }
  progress.finish();
  return out;
}

// ---------------------------------------------------------------------------------------------

LabelledFrames::LabelledFrames(std::vector<CachedFrame> frames) : frames_(std::move(frames)) {
  for (std::size_t i = 0; i < frames_.size(); ++i)
    by_key_[frame_key(frames_[i].sequence, frames_[i].index)] = i;
  labels_.resize(frames_.size());
}

std::size_t LabelledFrames::set_labels(const LabelSet& set) {
  for (auto& l : labels_) l.clear();
  std::size_t unmatched = 0;
  for (const auto& f : set.frames) {
    auto it = by_key_.find(frame_key(f.sequence, f.index));
    if (it == by_key_.end()) {
      ++unmatched;
      continue;
    }
    labels_[it->second] = f.labels;
  }
  return unmatched;
}

void LabelledFrames::select(double tau, bool ignore_below) {
  tau_ = tau;
  ignore_below_ = ignore_below;
}

std::pair<std::size_t, std::size_t> LabelledFrames::counts() const {
  std::size_t used = 0, ignored = 0;
  for (const auto& ls : labels_) {
    const SelectedLabels sel = select_labels(ls, tau_, ignore_below_);
    used += sel.boxes.size();
    ignored += sel.ignored.size();
  }
  return {used, ignored};
}

nn::TrainSample LabelledFrames::sample(std::size_t i) const {
  const CachedFrame& f = frames_.at(i);
  nn::TrainSample s;
  s.cloud = f.cloud;
  s.key = frame_key(f.sequence, f.index);
  SelectedLabels sel = select_labels(labels_[i], tau_, ignore_below_);
  s.boxes = std::move(sel.boxes);
  s.weights = std::move(sel.weights);
  s.ignored = std::move(sel.ignored);
  return s;
}

// ---------------------------------------------------------------------------------------------

TargetFineTuning::TargetFineTuning(const AdaptMethod& method, const RunContext& run)
    : frames_(cache_frames(*run.inputs.target, run.adaptation,
                           run.inputs.target_name + " adaptation", run.options.show_progress)),
      options_(run.options),
      curriculum_(method.traits().curriculum && run.options.curriculum),
      range_(run.inputs.target->info().bev_range) {
  if (const LabelSet* labels = run.inputs.labels) {
    const std::size_t unmatched = frames_.set_labels(*labels);
    if (unmatched == labels->frames.size() && !labels->frames.empty()) {
      throw DataError("labels", "frames",
                      "none of the label set's frames is in " + run.inputs.target_name + " train");
    }
  }
}

double TargetFineTuning::begin_epoch(const nn::EpochEvent& event) {
  const double tau = curriculum_ ? curriculum_tau(options_.schedule, event.epoch) : 0.0;
  frames_.select(tau, options_.ignore_below_tau);
  return tau;
}

// ---------------------------------------------------------------------------------------------

io::DetectionSet learner_detections(const LabelRequest& r, std::string_view method,
                                    const char* needs) {
  const LabelInputs& in = r.inputs;
  if (in.model.empty())
    throw UsageError("--method " + std::string(method) + " needs --model (" + needs + ")");
  r.provenance["model"] = {{"path", in.model.string()}, {"fnv1a64", core::file_digest(in.model)}};
  nlohmann::json what{{"kind", "single"},
                      {"model", r.provenance["model"]["fnv1a64"]},
                      {"input", r.provenance["input"]}};
  return cached(r.cache, "detections", what, [&] {
    nn::Detector detector = nn::Detector::load(in.model, in.device);
    return nn::detect_frames(detector, *in.dataset, r.indices, in.show_progress);
  });
}

LabelSet self_training_thresholds(const io::DetectionSet& det, const LabelOptions& o) {
  LabelSet out = labels_from_detections(det, "self-training detections");
  for (auto& f : out.frames) {
    std::erase_if(f.labels, [&](const Label& l) { return l.score < o.st_ignore; });
    for (auto& l : f.labels) l.ignore = l.score < o.st_positive;
  }
  return out;
}

LabelSet own_prediction_labels(const AdaptMethod& method, const LabelRequest& r) {
  r.provenance["options"] = {{"st_positive", r.options.st_positive},
                             {"st_ignore", r.options.st_ignore}};
  return self_training_thresholds(learner_detections(r, method.name(), "the source detector"),
                                  r.options);
}

namespace {

LabelSet scored_labels(const io::DetectionSet& set, double min_score, const std::string& source) {
  LabelSet out = labels_from_detections(set, source);
  for (auto& f : out.frames) {
    std::erase_if(f.labels, [&](const Label& l) { return l.score < min_score; });
  }
  return out;
}

}  // namespace

LabelSet cp_labels(const AdaptMethod& method, const LabelRequest& r) {
  const LabelInputs& in = r.inputs;
  const LabelOptions& o = r.options;
  nlohmann::json& prov = r.provenance;
  if (in.cp_model.empty()) {
    throw UsageError("--method " + std::string(method.name()) +
                     " needs --cp-model (the CP teacher)");
  }
  const std::string policy = effective_sharing(method, o);
  const bool planned = policy != "all";
  const double budget = policy == "full" ? std::numeric_limits<double>::infinity() : o.budget_ms;
  prov["cp_model"] = {{"path", in.cp_model.string()}, {"fnv1a64", core::file_digest(in.cp_model)}};
  nlohmann::json sharing{{"policy", policy}};
  if (planned) {
    sharing["budget_ms"] = std::isfinite(budget) ? nlohmann::json(budget) : nlohmann::json("inf");
    sharing["cell"] = o.cell;
    sharing["fading_seed"] = o.fading_seed;
    if (policy == "random") sharing["share_seed"] = o.share_seed;
  }
  nlohmann::json what{{"kind", "cp"},
                      {"cp_model", prov["cp_model"]["fnv1a64"]},
                      {"input", prov["input"]},
                      {"sharing", sharing}};
  const io::DetectionSet det = cached(r.cache, "detections", what, [&] {
    nn::CpDetector detector = nn::CpDetector::load(in.cp_model, in.device);
    if (!planned)
      return nn::detect_frames_cp(detector, *in.dataset, r.indices, nullptr, in.show_progress);
    comm::SharingOptions so;
    so.policy = policy;
    so.budget_ms = budget;
    so.cell_h = so.cell_w = o.cell;
    so.seed = o.share_seed;
    comm::ChannelOptions co;
    co.seed = o.fading_seed;
    nn::FeatureSharing fs(so, co);
    return nn::detect_frames_cp(detector, *in.dataset, r.indices, fs, in.show_progress);
  });
  const bool fov = effective_fov_filter(method, o);
  prov["options"] = {
      {"sharing", sharing}, {"score_threshold", o.score_threshold}, {"fov_filter", fov}};
  LabelSet labels;
  if (fov) {
    data::LabelFilterOptions fo = o.filter;
    fo.min_score = o.score_threshold;
    fo.show_progress = in.show_progress;
    prov["options"]["filter"] = data::to_json(fo);
    data::LabelFilterResult f =
        data::filter_label_set(det, *in.dataset, r.indices, fo, "CP detections", in.data_name);
    prov["filter_counts"] = f.labels.extra["fov_filter"]["counts"];
    labels = labels_from_detections(f.labels, "filtered CP detections");
  } else {
    labels = scored_labels(det, o.score_threshold, "CP detections");
  }
  if (det.extra.contains("sharing")) prov["sharing_options"] = det.extra.at("sharing");
  // The bytes each frame sent, for the communication statistics of the report.
  double bytes = 0;
  std::size_t frames_with_record = 0;
  for (const auto& f : det.frames) {
    if (f.extra.contains("sharing") && f.extra["sharing"].contains("packet_bytes")) {
      bytes += f.extra["sharing"]["packet_bytes"].get<double>();
      ++frames_with_record;
    }
  }
  if (frames_with_record > 0)
    prov["packet_bytes_per_frame"] = bytes / static_cast<double>(frames_with_record);
  return labels;
}

nn::PointPillars as_pointpillars(torch::nn::Module* m) {
  auto impl = std::dynamic_pointer_cast<nn::PointPillarsImpl>(m->shared_from_this());
  if (!impl) throw Error("adapt: the trained module is not a PointPillars");
  return nn::PointPillars(impl);
}

}  // namespace lde::adapt::detail
