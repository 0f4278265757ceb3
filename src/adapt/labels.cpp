#include "lde/adapt/labels.hpp"

#include <cmath>
#include <fstream>
#include <limits>

#include "lde/comm/channel.hpp"
#include "lde/comm/sharing.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/report.hpp"
#include "lde/core/progress.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/labels/baseline_json.hpp"
#include "lde/nn/cp_model.hpp"
#include "lde/nn/cp_sharing.hpp"
#include "lde/nn/detector.hpp"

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
    throw DataError(source, "coordinates", "labels must be in the learner frame, got \"" + set.coordinates + "\"");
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
      const std::string path = "frames[" + std::to_string(fi) + "].boxes[" + std::to_string(bi) + "]";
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
  if (!prov.at("method").is_string()) throw DataError(path.string(), "provenance.method", "must be a string");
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
  auto fail = [](const std::string& key, const std::string& why) { throw ConfigError("", key, why); };
  if (!(o.budget_ms >= 0)) fail("budget_ms", "must be >= 0 (ms) or inf");
  if (o.cell < 1) fail("cell", "must be >= 1");
  if (!(o.score_threshold >= 0 && o.score_threshold <= 1)) fail("score_threshold", "must be in [0, 1]");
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

std::string effective_sharing(Method m, const LabelOptions& o) {
  if (!o.sharing.empty()) return o.sharing;
  switch (m) {
    case Method::lde: return "greedy";
    case Method::lde_full: return "all";  // no selection, no budget (issue 13: greedy already sends
                                          // every positive-gap cell at T = 300 ms here)
    case Method::cp4adaptation: return "where2comm";
    default: return "";
  }
}

bool effective_fov_filter(Method m, const LabelOptions& o) {
  if (o.fov_filter) return *o.fov_filter;
  return m == Method::lde || m == Method::lde_full;
}

// ---------------------------------------------------------------------------------------------
// Digests and the cache

namespace {

constexpr std::uint64_t kFnvBasis = 0xcbf29ce484222325ULL;
constexpr std::uint64_t kFnvPrime = 0x100000001b3ULL;

std::uint64_t fnv1a(std::uint64_t h, const char* p, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(p[i]);
    h *= kFnvPrime;
  }
  return h;
}

std::string hex16(std::uint64_t h) { return fmt::format("{:016x}", h); }

}  // namespace

std::string file_digest(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path.string(), "cannot open for reading");
  std::uint64_t h = kFnvBasis;
  std::vector<char> buf(1 << 20);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    h = fnv1a(h, buf.data(), static_cast<std::size_t>(in.gcount()));
  }
  if (in.bad()) throw IoError(path.string(), "read failed");
  return hex16(h);
}

std::string json_digest(const nlohmann::json& j) {
  const std::string s = j.dump();
  return hex16(fnv1a(kFnvBasis, s.data(), s.size()));
}

std::filesystem::path LabelCache::path(const std::string& kind, const std::string& key) const {
  return dir_ / kind / (key + ".json");
}

std::optional<io::DetectionSet> LabelCache::get(const std::string& kind, const std::string& key) const {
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

void LabelCache::put(const std::string& kind, const std::string& key, const io::DetectionSet& set) const {
  std::filesystem::create_directories(dir_ / kind);
  io::write_detections(set, path(kind, key));
}

// ---------------------------------------------------------------------------------------------
// Making labels

namespace {

std::vector<std::size_t> split_indices(const LabelInputs& in) {
  if (!in.dataset) throw UsageError("make_labels: no dataset");
  auto idx = in.dataset->split(in.split);
  if (in.limit > 0 && idx.size() > in.limit) idx.resize(in.limit);
  if (idx.empty()) throw UsageError("split '" + in.split + "' of " + in.data_name + " has no frames");
  return idx;
}

nlohmann::json data_json(const LabelInputs& in, const std::vector<std::size_t>& idx) {
  nlohmann::json j;
  j["data"] = in.data_name;
  j["split"] = in.split;
  j["limit"] = in.limit;
  j["frames"] = idx.size();
  // For a dataset on disk the spec is a path: its index file is part of its identity.
  const auto yaml = std::filesystem::path(in.data_name) / "dataset.yaml";
  if (in.data_name.rfind("sim:", 0) != 0 && std::filesystem::exists(yaml)) {
    j["dataset_yaml"] = file_digest(yaml);
  }
  return j;
}

/// Detections from the cache or computed (and stored).
template <class Compute>
io::DetectionSet cached(const LabelCache* cache, const std::string& kind, const nlohmann::json& what,
                        Compute&& compute) {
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

LabelSet scored_labels(const io::DetectionSet& set, double min_score, const std::string& source) {
  LabelSet out = labels_from_detections(set, source);
  for (auto& f : out.frames) {
    std::erase_if(f.labels, [&](const Label& l) { return l.score < min_score; });
  }
  return out;
}

LabelSet ground_truth_labels(const LabelInputs& in, const std::vector<std::size_t>& idx,
                             const LabelOptions& o) {
  eval::GroundTruthOptions gt;
  gt.min_points = o.gt_min_points;
  gt.range = in.dataset->info().bev_range;
  LabelSet out;
  for (const std::size_t i : idx) {
    const core::Frame frame = in.dataset->frame(i);
    FrameLabels f{frame.sequence, frame.index, {}};
    for (const auto& b : eval::learner_ground_truth(frame, gt)) f.labels.push_back(Label{b});
    out.frames.push_back(std::move(f));
  }
  return out;
}

}  // namespace

namespace {

/// ST3D's thresholds on a detector's own predictions: below st_ignore dropped, the band
/// [st_ignore, st_positive) ignored by the assigner, the rest labels.
LabelSet self_training_thresholds(const io::DetectionSet& det, const LabelOptions& o) {
  LabelSet out = labels_from_detections(det, "self-training detections");
  for (auto& f : out.frames) {
    std::erase_if(f.labels, [&](const Label& l) { return l.score < o.st_ignore; });
    for (auto& l : f.labels) l.ignore = l.score < o.st_positive;
  }
  return out;
}

}  // namespace

LabelSet self_training_labels(nn::Detector& detector, const core::Dataset& dataset,
                              const std::vector<std::size_t>& indices, const LabelOptions& o,
                              bool show_progress) {
  return self_training_thresholds(nn::detect_frames(detector, dataset, indices, show_progress), o);
}

LabelSet make_labels(Method method, const LabelInputs& in, const LabelOptions& o,
                     const LabelCache* cache) {
  validate(o);
  const auto idx = split_indices(in);
  nlohmann::json prov;
  prov["method"] = std::string(to_string(method));
  prov["input"] = data_json(in, idx);
  LabelSet labels;

  switch (method) {
    case Method::upper_bound: {
      prov["source"] = "ground truth (learner's own, DESIGN §11)";
      prov["options"] = {{"gt_min_points", o.gt_min_points}};
      labels = ground_truth_labels(in, idx, o);
      break;
    }
    case Method::st: {
      if (in.model.empty()) throw UsageError("--method st needs --model (the source detector)");
      prov["model"] = {{"path", in.model.string()}, {"fnv1a64", file_digest(in.model)}};
      prov["options"] = {{"st_positive", o.st_positive}, {"st_ignore", o.st_ignore}};
      nlohmann::json what{{"kind", "single"}, {"model", prov["model"]["fnv1a64"]}, {"input", prov["input"]}};
      const io::DetectionSet det = cached(cache, "detections", what, [&] {
        nn::Detector detector = nn::Detector::load(in.model, in.device);
        return nn::detect_frames(detector, *in.dataset, idx, in.show_progress);
      });
      labels = self_training_thresholds(det, o);
      break;
    }
    case Method::cp4adaptation:
    case Method::lde:
    case Method::lde_full: {
      if (in.cp_model.empty()) {
        throw UsageError("--method " + std::string(to_string(method)) + " needs --cp-model (the CP teacher)");
      }
      const std::string policy = effective_sharing(method, o);
      const bool planned = policy != "all";
      const double budget = policy == "full" ? std::numeric_limits<double>::infinity() : o.budget_ms;
      prov["cp_model"] = {{"path", in.cp_model.string()}, {"fnv1a64", file_digest(in.cp_model)}};
      nlohmann::json sharing{{"policy", policy}};
      if (planned) {
        sharing["budget_ms"] = std::isfinite(budget) ? nlohmann::json(budget) : nlohmann::json("inf");
        sharing["cell"] = o.cell;
        sharing["fading_seed"] = o.fading_seed;
        if (policy == "random") sharing["share_seed"] = o.share_seed;
      }
      nlohmann::json what{{"kind", "cp"}, {"cp_model", prov["cp_model"]["fnv1a64"]},
                          {"input", prov["input"]}, {"sharing", sharing}};
      const io::DetectionSet det = cached(cache, "detections", what, [&] {
        nn::CpDetector detector = nn::CpDetector::load(in.cp_model, in.device);
        if (!planned) return nn::detect_frames_cp(detector, *in.dataset, idx, nullptr, in.show_progress);
        comm::SharingOptions so;
        so.policy = policy;
        so.budget_ms = budget;
        so.cell_h = so.cell_w = o.cell;
        so.seed = o.share_seed;
        comm::ChannelOptions co;
        co.seed = o.fading_seed;
        nn::FeatureSharing fs(so, co);
        return nn::detect_frames_cp(detector, *in.dataset, idx, fs, in.show_progress);
      });
      const bool fov = effective_fov_filter(method, o);
      prov["options"] = {{"sharing", sharing}, {"score_threshold", o.score_threshold}, {"fov_filter", fov}};
      if (fov) {
        data::LabelFilterOptions fo = o.filter;
        fo.min_score = o.score_threshold;
        fo.show_progress = in.show_progress;
        prov["options"]["filter"] = data::to_json(fo);
        data::LabelFilterResult r = data::filter_label_set(det, *in.dataset, idx, fo, "CP detections", in.data_name);
        prov["filter_counts"] = r.labels.extra["fov_filter"]["counts"];
        labels = labels_from_detections(r.labels, "filtered CP detections");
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
      if (frames_with_record > 0) prov["packet_bytes_per_frame"] = bytes / static_cast<double>(frames_with_record);
      break;
    }
    case Method::cpd: {
      labels::validate(o.cpd);
      prov["source"] = "commonsense prototypes on the learner's own cloud (CPD, simplified)";
      prov["options"] = {{"cpd", labels::to_json(o.cpd)}};
      // Candidates per frame, prototypes over the whole split (CPD builds them from the dataset),
      // then every frame's refinement.
      std::vector<std::pair<std::string, int>> keys;
      std::vector<labels::CpdCandidates> frames;
      {
        Progress progress("cpd candidates", idx.size(),
                          ProgressOptions{in.show_progress ? ProgressOptions::Mode::automatic
                                                           : ProgressOptions::Mode::silent});
        for (const std::size_t i : idx) {
          const core::Frame frame = in.dataset->frame(i);
          keys.emplace_back(frame.sequence, frame.index);
          frames.push_back(labels::cpd_candidates(frame.learner().cloud, o.cpd));
          progress.advance();
        }
      }
      std::vector<labels::CpdCandidate> all;
      for (const auto& f : frames) all.insert(all.end(), f.candidates.begin(), f.candidates.end());
      const labels::CpdPrototypes protos = labels::cpd_prototypes(all, o.cpd);
      prov["prototypes"] = protos.lwh.size();
      for (std::size_t k = 0; k < frames.size(); ++k) {
        FrameLabels fl{keys[k].first, keys[k].second, {}};
        for (const auto& l : labels::cpd_refine(frames[k], protos, o.cpd)) {
          fl.labels.push_back(Label{l.box, static_cast<float>(l.css), static_cast<float>(l.weight), false});
        }
        labels.frames.push_back(std::move(fl));
      }
      break;
    }
    case Method::dota: {
      if (in.model.empty()) throw UsageError("--method dota needs --model (the preliminary detections)");
      labels::validate(o.dota);
      prov["model"] = {{"path", in.model.string()}, {"fnv1a64", file_digest(in.model)}};
      prov["source"] = "the other agents' broadcast boxes + the learner's detections passing MBE (DOtA, simplified)";
      prov["options"] = {{"dota", labels::to_json(o.dota)}};
      nlohmann::json what{{"kind", "single"}, {"model", prov["model"]["fnv1a64"]}, {"input", prov["input"]}};
      const io::DetectionSet det = cached(cache, "detections", what, [&] {
        nn::Detector detector = nn::Detector::load(in.model, in.device);
        return nn::detect_frames(detector, *in.dataset, idx, in.show_progress);
      });
      std::size_t kept = 0, rejected = 0, broadcast = 0;
      Progress progress("dota labels", idx.size(),
                        ProgressOptions{in.show_progress ? ProgressOptions::Mode::automatic
                                                         : ProgressOptions::Mode::silent});
      for (const std::size_t i : idx) {
        const core::Frame frame = in.dataset->frame(i);
        std::vector<core::Box3D> boxes;
        std::vector<float> scores;
        if (const io::FrameDetections* fd = det.find(frame.sequence, frame.index)) {
          for (const auto& d : fd->boxes) {
            boxes.push_back(d.box);
            scores.push_back(static_cast<float>(d.score.value_or(1.0)));
          }
        }
        const auto scans = labels::learner_frame_scans(frame, o.dota);
        const auto agent_boxes = labels::broadcast_boxes(frame);
        FrameLabels fl{frame.sequence, frame.index, {}};
        for (const auto& l : labels::dota_pseudo_labels(agent_boxes, boxes, scores, scans, o.dota)) {
          // DOtA trains on the labels that pass and keeps the rejected ones apart: ignored here.
          fl.labels.push_back(Label{l.box, static_cast<float>(l.detector_score), static_cast<float>(l.quality), !l.kept});
          broadcast += l.source == labels::DotaSource::broadcast;
          (l.kept ? kept : rejected) += 1;
        }
        labels.frames.push_back(std::move(fl));
        progress.advance();
      }
      prov["counts"] = {{"broadcast", broadcast}, {"kept", kept}, {"rejected_ignored", rejected}};
      break;
    }
    case Method::pretrained:
    case Method::adabn:
    case Method::sn:
      throw UsageError("--method " + std::string(to_string(method)) +
                       " trains on no target label set of its own (see docs/methods.md)");
  }
  labels.provenance = prov;
  log().info("{} labels: {} in {} frames of {} {}", to_string(method), labels.size(),
             labels.frames.size(), in.data_name, in.split);
  return labels;
}

void check_labels_match(const LabelSet& labels, const std::string& source, const std::string& data_name,
                        const std::string& split) {
  const auto& p = labels.provenance;
  if (!p.contains("input") || !p["input"].contains("data") || !p["input"].contains("split")) {
    throw DataError(source, "provenance.input", "missing: cannot tell which data the labels are for");
  }
  const std::string d = p["input"]["data"].get<std::string>(), s = p["input"]["split"].get<std::string>();
  if (d != data_name) {
    throw DataError(source, "provenance.input.data", "labels are for '" + d + "', not for --data " + data_name);
  }
  const auto norm = [](const std::string& x) { return x == "adaptation" ? std::string("train") : x; };
  if (norm(s) != norm(split)) {
    throw DataError(source, "provenance.input.split", "labels are for split '" + s + "', not '" + split + "'");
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
