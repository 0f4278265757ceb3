#include "lde/eval/report.hpp"

#include <fmt/format.h>

#include <cmath>

namespace lde::eval {

using nlohmann::ordered_json;

namespace {

ordered_json opt_value(const std::optional<double>& v) {
  return v ? ordered_json(*v) : ordered_json(nullptr);
}

std::string percent(const std::optional<double>& v) {
  return v ? fmt::format("{:.2f}", 100.0 * *v) : "n/a";
}

}  // namespace

std::string threshold_key(double iou) { return fmt::format("{}", std::lround(iou * 100.0)); }

ordered_json metrics_to_json(const Metrics& m) {
  ordered_json j;
  j["n_gt"] = m.n_gt;
  j["n_detections"] = m.n_detections;
  for (const auto& t : m.thresholds) j["ap" + threshold_key(t.iou_threshold)] = opt_value(t.ap);
  for (const auto& t : m.thresholds) {
    const std::string k = threshold_key(t.iou_threshold);
    j["recall" + k] = opt_value(t.recall);
    j["precision" + k] = opt_value(t.precision);
    j["tp" + k] = t.tp;
  }
  if (!m.thresholds.empty()) j["n_counted"] = m.thresholds.front().n_counted;
  return j;
}

ordered_json to_json(const EvalResult& r, const ordered_json& protocol) {
  ordered_json p = ordered_json::object();
  p["iou"] = "bev-rotated";
  p["ap"] = "voc-all-point";
  p["matching"] = "greedy by descending score, each ground truth matched at most once";
  p["sort"] = r.per_frame_sort ? "per-frame" : "global";
  ordered_json thr = ordered_json::array();
  for (const auto& t : r.overall.thresholds) thr.push_back(t.iou_threshold);
  p["iou_thresholds"] = thr;
  p["score_threshold"] = opt_value(r.score_threshold);
  for (const auto& [k, v] : protocol.items()) p[k] = v;

  ordered_json j;
  j["format"] = "lde-eval";
  j["version"] = 1;
  j["protocol"] = p;
  j["frames"] = r.n_frames;
  const ordered_json overall = metrics_to_json(r.overall);  // named: items() must not outlive it
  for (const auto& [k, v] : overall.items()) j[k] = v;
  ordered_json bands = ordered_json::array();
  for (const auto& b : r.bands) {
    ordered_json jb;
    jb["name"] = b.band.name;
    jb["min_m"] = b.band.min_m;
    jb["max_m"] = std::isfinite(b.band.max_m) ? ordered_json(b.band.max_m) : ordered_json(nullptr);
    const ordered_json m = metrics_to_json(b.metrics);
    for (const auto& [k, v] : m.items()) jb[k] = v;
    bands.push_back(std::move(jb));
  }
  j["bands"] = std::move(bands);
  return j;
}

std::string format_table(const EvalResult& r) {
  std::string out;
  std::string header = fmt::format("{:<10}", "");
  for (const auto& t : r.overall.thresholds)
    header += fmt::format(" {:>7}", "AP@" + fmt::format("{:g}", t.iou_threshold));
  for (const auto& t : r.overall.thresholds) {
    const std::string s = fmt::format("{:g}", t.iou_threshold);
    header += fmt::format(" {:>7} {:>7}", "R@" + s, "P@" + s);
  }
  header += fmt::format(" {:>6} {:>6}", "GT", "Det");
  out += header + "\n";
  auto row = [&](const std::string& name, const Metrics& m) {
    std::string line = fmt::format("{:<10}", name);
    for (const auto& t : m.thresholds) line += fmt::format(" {:>7}", percent(t.ap));
    for (const auto& t : m.thresholds)
      line += fmt::format(" {:>7} {:>7}", percent(t.recall), percent(t.precision));
    line += fmt::format(" {:>6} {:>6}", m.n_gt, m.n_detections);
    out += line + "\n";
  };
  row("all", r.overall);
  for (const auto& b : r.bands) row(b.band.name, b.metrics);
  out += fmt::format("AP, recall (R), precision (P) in %; {} sort over {} frames{}.\n",
                     r.per_frame_sort ? "per-frame (OpenCOOD original)" : "global", r.n_frames,
                     r.score_threshold ? fmt::format("; R/P count detections with score >= {:g}",
                                                     *r.score_threshold)
                                       : "; R/P count every detection");
  return out;
}

LabelQualityResult evaluate_labels(std::span<const EvalFrame> frames, std::optional<double> score_threshold,
                                   bool scored) {
  LabelQualityResult r;
  r.n_frames = frames.size();
  r.score_threshold = score_threshold;
  r.scored = scored;
  r.overall = label_quality(frames, {0.3, 0.5}, score_threshold);
  return r;
}

ordered_json to_json(const LabelQualityResult& r, const ordered_json& protocol) {
  ordered_json p = protocol;
  p["label_quality"] = r.scored ? "labels ranked by score" : "labels in file order (no scores)";
  ordered_json j;
  j["format"] = "lde-label-quality";
  j["version"] = 1;
  j["protocol"] = p;
  j["frames"] = r.n_frames;
  j["score_threshold"] = opt_value(r.score_threshold);
  const ordered_json metrics = metrics_to_json(r.overall);
  for (const auto& [k, v] : metrics.items()) {
    if (k.rfind("ap", 0) != 0) j[k] = v;  // no AP for a label set
  }
  return j;
}

std::string format_label_quality(const LabelQualityResult& r) {
  const std::size_t counted = r.overall.thresholds.empty() ? r.overall.n_detections : r.overall.thresholds.front().n_counted;
  std::string s = fmt::format("label quality over {} frames: {} labels{}, {} ground-truth objects\n", r.n_frames,
                              r.overall.n_detections,
                              r.score_threshold ? fmt::format(", {} of them with score >= {:g}", counted, *r.score_threshold)
                                                : std::string(),
                              r.overall.n_gt);
  auto pct = [](const std::optional<double>& v) { return v ? fmt::format("{:6.2f}", 100.0 * *v) : std::string("   n/a"); };
  for (const auto& t : r.overall.thresholds) {
    s += fmt::format("  IoU {:.1f}: recall {}  precision {}  ({} true positives)\n", t.iou_threshold, pct(t.recall),
                     pct(t.precision), t.tp);
  }
  s += fmt::format("recall, precision in %; matching as AP's (docs/evaluation.md){}\n",
                   r.scored ? ", highest score first" : ", labels in file order (no scores)");
  return s;
}

}  // namespace lde::eval
