#include "lde/io/detections.hpp"

#include <fmt/format.h>

#include <cmath>
#include <map>
#include <set>
#include <utility>

#include "json_fields.hpp"
#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::io {

namespace {

using detail::JsonField;
using nlohmann::json;
using nlohmann::ordered_json;

constexpr const char* kFormatName = "lde-detections";
const std::set<std::string> kTopKeys{"format", "version", "coordinates", "frames"};
const std::set<std::string> kFrameKeys{"sequence", "index", "boxes"};
const std::set<std::string> kBoxKeys{"x", "y", "z", "l", "w", "h", "yaw", "score", "class"};

json extra_of(const JsonField& f, const std::set<std::string>& known) {
  json extra = json::object();
  for (const auto& [k, v] : f.raw().items()) {
    if (!known.contains(k)) extra[k] = v;
  }
  return extra;
}

// Bounds of a box in the learner's sensor frame: 10 km is beyond any LiDAR's range and 1 km beyond
// any object's size. Finite but absurd values (1e39 m) otherwise reach the target assigner and a
// fine-tuning run diverges at its first step.
constexpr double kMaxCentreM = 1e4;
constexpr double kMaxSizeM = 1e3;

Detection read_box(const JsonField& b) {
  b.require_object();
  Detection d;
  d.box.x = b.at("x").number_in(-kMaxCentreM, kMaxCentreM);
  d.box.y = b.at("y").number_in(-kMaxCentreM, kMaxCentreM);
  d.box.z = b.at("z").number_in(-kMaxCentreM, kMaxCentreM);
  d.box.l = b.at("l").number_in(0, kMaxSizeM);
  d.box.w = b.at("w").number_in(0, kMaxSizeM);
  d.box.h = b.at("h").number_in(0, kMaxSizeM);
  d.box.yaw = b.at("yaw").number();
  if (auto s = b.find("score")) d.score = s->number();
  d.cls = b.at("class").str();
  if (d.cls.empty()) b.at("class").fail("empty class name");
  d.extra = extra_of(b, kBoxKeys);
  return d;
}

// Builds the document with the known keys first (in the order of the format description), then
// the kept extra keys; works for json and ordered_json.
template <class J>
void put_extra(J& out, const json& extra) {
  for (const auto& [k, v] : extra.items()) {
    if (!out.contains(k)) out[k] = J(v);
  }
}

template <class J>
J build(const DetectionSet& set) {
  J top = J::object();
  top["format"] = kFormatName;
  top["version"] = kDetectionsFormatVersion;
  top["coordinates"] = set.coordinates;
  J frames = J::array();
  for (const auto& f : set.frames) {
    J jf = J::object();
    jf["sequence"] = f.sequence;
    jf["index"] = f.index;
    J boxes = J::array();
    for (const auto& d : f.boxes) {
      J b = J::object();
      b["x"] = d.box.x;
      b["y"] = d.box.y;
      b["z"] = d.box.z;
      b["l"] = d.box.l;
      b["w"] = d.box.w;
      b["h"] = d.box.h;
      b["yaw"] = d.box.yaw;
      if (d.score) b["score"] = *d.score;
      b["class"] = d.cls;
      put_extra(b, d.extra);
      boxes.push_back(std::move(b));
    }
    jf["boxes"] = std::move(boxes);
    put_extra(jf, f.extra);
    frames.push_back(std::move(jf));
  }
  top["frames"] = std::move(frames);
  put_extra(top, set.extra);
  return top;
}

}  // namespace

const FrameDetections* DetectionSet::find(const std::string& sequence, int index) const {
  for (const auto& f : frames) {
    if (f.index == index && f.sequence == sequence) return &f;
  }
  return nullptr;
}

DetectionSet detections_from_json(const json& j, const std::string& source) {
  const JsonField top(j, source, "");
  top.require_object();
  const std::string format = top.at("format").str();
  if (format != kFormatName) {
    top.at("format").fail("expected \"" + std::string(kFormatName) + "\", got \"" + format + "\"");
  }
  const auto version = top.at("version").integer();
  if (version != kDetectionsFormatVersion) {
    top.at("version").fail("unsupported version " + std::to_string(version) +
                           " (this build reads " + std::to_string(kDetectionsFormatVersion) + ")");
  }
  DetectionSet set;
  set.coordinates = top.at("coordinates").str();
  if (set.coordinates != "learner") {
    top.at("coordinates")
        .fail("only \"learner\" coordinates are supported, got \"" + set.coordinates + "\"");
  }
  const JsonField frames = top.at("frames");
  const std::size_t n = frames.array_size();
  set.frames.reserve(n);
  std::map<std::pair<std::string, int>, std::size_t> seen;
  for (std::size_t i = 0; i < n; ++i) {
    const JsonField f = frames[i];
    f.require_object();
    FrameDetections fd;
    fd.sequence = f.at("sequence").str();
    fd.index = static_cast<int>(f.at("index").integer(0, std::numeric_limits<int>::max()));
    auto [it, inserted] = seen.emplace(std::make_pair(fd.sequence, fd.index), i);
    if (!inserted) {
      f.fail("frame (" + fd.sequence + ", " + std::to_string(fd.index) +
             ") already listed at frames[" + std::to_string(it->second) + "]");
    }
    const JsonField boxes = f.at("boxes");
    const std::size_t m = boxes.array_size();
    fd.boxes.reserve(m);
    for (std::size_t k = 0; k < m; ++k) fd.boxes.push_back(read_box(boxes[k]));
    fd.extra = extra_of(f, kFrameKeys);
    set.frames.push_back(std::move(fd));
  }
  set.extra = extra_of(top, kTopKeys);
  return set;
}

DetectionSet read_detections(const std::filesystem::path& path) {
  const std::string text = read_file(path);
  return detections_from_json(detail::parse_json(text, path.string()), path.string());
}

json to_json(const DetectionSet& set) { return build<json>(set); }

void write_detections(const DetectionSet& set, const std::filesystem::path& path) {
  for (std::size_t i = 0; i < set.frames.size(); ++i) {
    for (std::size_t k = 0; k < set.frames[i].boxes.size(); ++k) {
      const auto& d = set.frames[i].boxes[k];
      const auto& b = d.box;
      for (double v : {b.x, b.y, b.z, b.l, b.w, b.h, b.yaw, d.score.value_or(0.0)}) {
        if (!std::isfinite(v)) {
          throw DataError(path.string(),
                          "frames[" + std::to_string(i) + "].boxes[" + std::to_string(k) + "]",
                          "refusing to write a non-finite value");
        }
      }
      // What the reader would refuse is not written either.
      const bool inside = std::abs(b.x) <= kMaxCentreM && std::abs(b.y) <= kMaxCentreM && std::abs(b.z) <= kMaxCentreM &&
                          b.l >= 0 && b.l <= kMaxSizeM && b.w >= 0 && b.w <= kMaxSizeM && b.h >= 0 && b.h <= kMaxSizeM;
      if (!inside) {
        throw DataError(path.string(), "frames[" + std::to_string(i) + "].boxes[" + std::to_string(k) + "]",
                        fmt::format("refusing to write a box outside the format's bounds (centre within {} m, sizes "
                                    "in [0, {}] m)",
                                    kMaxCentreM, kMaxSizeM));
      }
    }
  }
  // One frame header per line and one box per line: readable, diff-friendly, still compact.
  const ordered_json doc = build<ordered_json>(set);
  std::string out = "{";
  bool first = true;
  for (const auto& [k, v] : doc.items()) {
    out += first ? "\n " : ",\n ";
    first = false;
    out += json(k).dump() + ": ";
    if (k != "frames" || v.empty()) {
      out += v.dump();
      continue;
    }
    out += "[";
    for (std::size_t i = 0; i < v.size(); ++i) {
      out += i ? ",\n  {" : "\n  {";
      bool first_key = true;
      for (const auto& [fk, fv] : v[i].items()) {
        out += first_key ? "" : ", ";
        first_key = false;
        out += json(fk).dump() + ": ";
        if (fk != "boxes" || fv.empty()) {
          out += fv.dump();
          continue;
        }
        out += "[";
        for (std::size_t b = 0; b < fv.size(); ++b)
          out += (b ? ",\n    " : "\n    ") + fv[b].dump();
        out += "]";
      }
      out += "}";
    }
    out += "\n ]";
  }
  out += "\n}\n";
  write_file_atomic(path, out);
}

}  // namespace lde::io
