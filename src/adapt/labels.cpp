#include "lde/adapt/labels.hpp"

#include <cmath>
#include <fstream>
#include <limits>

#include "lde/adapt/method.hpp"
#include "lde/core/digest.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/report.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/labels/baseline_json.hpp"
#include "lde/nn/cp_model.hpp"
#include "lde/nn/cp_sharing.hpp"
#include "lde/nn/detector.hpp"
#include "methods/common.hpp"

namespace lde::adapt {

// ---------------------------------------------------------------------------------------------
// The label set and its file

const FrameLabels* LabelSet::find(const std::string& sequence, int index) const {
  for (const auto& f : frames) {
    if (f.index == index && f.sequence == sequence) return &f;
  }
  return nullptr;
}

std::size_t LabelSet::size() const {
  std::size_t n = 0;
  for (const auto& f : frames) n += f.labels.size();
  return n;
}

LabelSet labels_from_detections(const io::DetectionSet& set, const std::string& source) {
  if (set.coordinates != "learner") {
    throw DataError(source, "coordinates",
                    "labels must be in the learner frame, got \"" + set.coordinates + "\"");
  }
  LabelSet out;
  if (set.extra.contains("provenance")) out.provenance = set.extra.at("provenance");
  out.frames.reserve(set.frames.size());
  for (std::size_t fi = 0; fi < set.frames.size(); ++fi) {
    const auto& f = set.frames[fi];
    FrameLabels fl{f.sequence, f.index, {}};
    fl.labels.reserve(f.boxes.size());
    for (std::size_t bi = 0; bi < f.boxes.size(); ++bi) {
      const auto& d = f.boxes[bi];
      const std::string path =
          "frames[" + std::to_string(fi) + "].boxes[" + std::to_string(bi) + "]";
      Label l;
      l.box = d.box;
      l.score = d.score ? static_cast<float>(*d.score) : 1.0f;
      if (d.extra.contains("weight")) {
        const auto& w = d.extra.at("weight");
        if (!w.is_number() || !std::isfinite(w.get<double>()) || w.get<double>() < 0) {
          throw DataError(source, path + ".weight", "must be a finite number >= 0");
        }
        l.weight = w.get<float>();
      }
      if (d.extra.contains("ignore")) {
        const auto& ig = d.extra.at("ignore");
        if (!ig.is_boolean()) throw DataError(source, path + ".ignore", "must be true or false");
        l.ignore = ig.get<bool>();
      }
      fl.labels.push_back(l);
    }
    out.frames.push_back(std::move(fl));
  }
  return out;
}

io::DetectionSet to_detections(const LabelSet& labels) {
  io::DetectionSet set;
  set.coordinates = "learner";
  set.extra["provenance"] = labels.provenance;
  set.extra["label_format_version"] = kLabelFormatVersion;
  set.frames.reserve(labels.frames.size());
  for (const auto& f : labels.frames) {
    io::FrameDetections fd;
    fd.sequence = f.sequence;
    fd.index = f.index;
    for (const auto& l : f.labels) {
      io::Detection d;
      d.box = l.box;
      d.score = l.score;
      if (l.weight != 1.0f) d.extra["weight"] = l.weight;
      if (l.ignore) d.extra["ignore"] = true;
      fd.boxes.push_back(std::move(d));
    }
    set.frames.push_back(std::move(fd));
  }
  return set;
}

LabelSet read_label_set(const std::filesystem::path& path) {
  const io::DetectionSet set = io::read_detections(path);
  if (!set.extra.contains("provenance") || !set.extra.at("provenance").is_object() ||
      !set.extra.at("provenance").contains("method")) {
    throw DataError(path.string(), "provenance",
                    "not a label file written by `lde labels` (no provenance with a method)");
  }
  // The fields that lde adapt reads from the provenance, by type (a number where a name belongs
  // escaped as nlohmann's type_error: found by scripts/malformed.sh).
  const auto& prov = set.extra.at("provenance");
  if (!prov.at("method").is_string())
    throw DataError(path.string(), "provenance.method", "must be a string");
  if (prov.contains("input")) {
    const auto& in = prov.at("input");
    if (!in.is_object()) throw DataError(path.string(), "provenance.input", "must be an object");
    for (const char* key : {"data", "split"}) {
      if (in.contains(key) && !in.at(key).is_string()) {
        throw DataError(path.string(), std::string("provenance.input.") + key, "must be a string");
      }
    }
  }
  return labels_from_detections(set, path.string());
}

void write_label_set(const LabelSet& labels, const std::filesystem::path& path) {
  io::write_detections(to_detections(labels), path);
}

// ---------------------------------------------------------------------------------------------
// Options

void validate(const LabelOptions& o) {
  auto fail = [](const std::string& key, const std::string& why) {
    throw ConfigError("", key, why);
  };
  if (!(o.budget_ms >= 0)) fail("budget_ms", "must be >= 0 (ms) or inf");
  if (o.cell < 1) fail("cell", "must be >= 1");
  if (!(o.score_threshold >= 0 && o.score_threshold <= 1))
    fail("score_threshold", "must be in [0, 1]");
  if (!(o.st_ignore >= 0 && o.st_ignore <= o.st_positive && o.st_positive <= 1)) {
    fail("st_positive/st_ignore", "need 0 <= st_ignore <= st_positive <= 1");
  }
  if (o.gt_min_points < 0) fail("gt_min_points", "must be >= 0");
  labels::validate(o.cpd);
  labels::validate(o.dota);
  if (!o.sharing.empty()) {
    comm::SharingOptions so;
    so.policy = o.sharing;
    if (o.sharing != "all") comm::validate(so);
  }
  data::validate(o.filter);
}

// ---------------------------------------------------------------------------------------------
// The cache

std::filesystem::path LabelCache::path(const std::string& kind, const std::string& key) const {
  return dir_ / kind / (key + ".json");
}

std::optional<io::DetectionSet> LabelCache::get(const std::string& kind,
                                                const std::string& key) const {
  const auto p = path(kind, key);
  if (!std::filesystem::exists(p)) return std::nullopt;
  try {
    return io::read_detections(p);
  } catch (const Error& e) {
    // Only complete files are ever renamed into place, so this is damage from outside: recompute.
    log().warn("label cache: {} is unreadable ({}); recomputing it", p.string(), e.what());
    return std::nullopt;
  }
}

void LabelCache::put(const std::string& kind, const std::string& key,
                     const io::DetectionSet& set) const {
  std::filesystem::create_directories(dir_ / kind);
  io::write_detections(set, path(kind, key));
}

// ---------------------------------------------------------------------------------------------
// Making labels

namespace {

nlohmann::json data_json(const LabelInputs& in, const std::vector<std::size_t>& idx) {
  nlohmann::json j;
  j["data"] = in.data_name;
  j["split"] = in.split;
  j["limit"] = in.limit;
  j["frames"] = idx.size();
  // For a dataset on disk the spec is a path: its index file is part of its identity.
  const auto yaml = std::filesystem::path(in.data_name) / "dataset.yaml";
  if (in.data_name.rfind("sim:", 0) != 0 && std::filesystem::exists(yaml)) {
    j["dataset_yaml"] = core::file_digest(yaml);
  }
  return j;
}

}  // namespace

LabelSet self_training_labels(nn::Detector& detector, const core::Dataset& dataset,
                              const std::vector<std::size_t>& indices, const LabelOptions& o,
                              bool show_progress) {
  return detail::self_training_thresholds(
      nn::detect_frames(detector, dataset, indices, show_progress), o);
}

LabelSet make_labels(const AdaptMethod& method, const LabelInputs& in, const LabelOptions& o,
                     const LabelCache* cache) {
  validate(o);
  if (!in.dataset) throw UsageError("make_labels: no dataset");
  const auto idx = core::split_indices(*in.dataset, in.split, in.limit);
  if (idx.empty())
    throw UsageError("split '" + in.split + "' of " + in.data_name + " has no frames");
  nlohmann::json prov;
  prov["method"] = std::string(method.name());
  prov["input"] = data_json(in, idx);
  LabelSet labels = method.make_labels(LabelRequest{in, idx, o, cache, prov});
  labels.provenance = prov;
  log().info("{} labels: {} in {} frames of {} {}", method.name(), labels.size(),
             labels.frames.size(), in.data_name, in.split);
  return labels;
}

std::optional<LabelSet> resolve_labels(const AdaptMethod& method, const LabelInputs& in,
                                       const LabelOptions& options, const ResolveLabels& how) {
  if (!how.file.empty()) {
    if (!method.traits().target_labels) {
      throw UsageError("--labels: --method " + std::string(method.name()) +
                       " does not train on a label file");
    }
    LabelSet labels = read_label_set(how.file);
    check_labels_match(labels, how.file.string(), in.data_name, in.split);
    const std::string m = labels.provenance.value("method", "");
    // lde-full's labels are lde's with every feature shared: the one substitution that is meant.
    if (m != method.name() && !(method.name() == "lde" && m == "lde-full")) {
      log().warn("{} holds labels of method '{}', used for --method {}", how.file.string(), m,
                 method.name());
    }
    return labels;
  }
  if (!method.traits().target_labels) return std::nullopt;
  return make_labels(method, in, options, how.cache);
}

void check_labels_match(const LabelSet& labels, const std::string& source,
                        const std::string& data_name, const std::string& split) {
  const auto& p = labels.provenance;
  if (!p.contains("input") || !p["input"].contains("data") || !p["input"].contains("split")) {
    throw DataError(source, "provenance.input",
                    "missing: cannot tell which data the labels are for");
  }
  const std::string d = p["input"]["data"].get<std::string>(),
                    s = p["input"]["split"].get<std::string>();
  if (d != data_name) {
    throw DataError(source, "provenance.input.data",
                    "labels are for '" + d + "', not for --data " + data_name);
  }
  const auto norm = [](const std::string& x) {
    return x == "adaptation" ? std::string("train") : x;
  };
  if (norm(s) != norm(split)) {
    throw DataError(source, "provenance.input.split",
                    "labels are for split '" + s + "', not '" + split + "'");
  }
}

nlohmann::ordered_json label_quality_json(const LabelSet& labels, const core::Dataset& dataset,
                                          const std::vector<std::size_t>& indices) {
  eval::GroundTruthOptions gt;
  gt.range = dataset.info().bev_range;
  std::vector<eval::EvalFrame> frames;
  for (const std::size_t i : indices) {
    const core::Frame frame = dataset.frame(i);
    eval::EvalFrame ef;
    ef.gt = eval::learner_ground_truth(frame, gt);
    if (const FrameLabels* f = labels.find(frame.sequence, frame.index)) {
      for (const auto& l : f->labels) {
        if (l.ignore || !gt.range.contains(l.box.x, l.box.y)) continue;
        ef.detections.push_back(l.box);
        ef.scores.push_back(l.score);
      }
    }
    frames.push_back(std::move(ef));
  }
  return eval::metrics_to_json(eval::label_quality(frames));
}

}  // namespace lde::adapt
