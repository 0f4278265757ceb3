#include "lde/eval/ap.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"

namespace lde::eval {

namespace {

// One detection after matching at one threshold.
struct Ranked {
  double score;
  char tp;
};

// Descending-score order of a frame's detections; ties keep input order. Without scores: input
// order.
std::vector<std::size_t> score_order(const EvalFrame& f) {
  std::vector<std::size_t> order(f.detections.size());
  std::iota(order.begin(), order.end(), 0);
  if (!f.scores.empty()) {
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return f.scores[a] > f.scores[b]; });
  }
  return order;
}

void check_frame(const EvalFrame& f, std::size_t i, bool scores_required) {
  const std::string where = fmt::format("frames[{}]", i);
  if (f.scores.empty()) {
    if (scores_required && !f.detections.empty()) {
      throw DataError("evaluation", where + ".scores", "detections need scores for AP");
    }
    return;
  }
  if (f.scores.size() != f.detections.size()) {
    throw DataError(
        "evaluation", where + ".scores",
        fmt::format("{} scores for {} detections", f.scores.size(), f.detections.size()));
  }
  for (std::size_t k = 0; k < f.scores.size(); ++k) {
    if (!std::isfinite(f.scores[k])) {
      throw DataError("evaluation", fmt::format("{}.scores[{}]", where, k), "score is not finite");
    }
  }
}

std::vector<EvalFrame> restrict_to_band(std::span<const EvalFrame> frames,
                                        const DistanceBand& band) {
  std::vector<EvalFrame> out(frames.size());
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const EvalFrame& f = frames[i];
    for (const auto& g : f.gt)
      if (band.contains(g)) out[i].gt.push_back(g);
    for (std::size_t k = 0; k < f.detections.size(); ++k) {
      if (!band.contains(f.detections[k])) continue;
      out[i].detections.push_back(f.detections[k]);
      if (!f.scores.empty()) out[i].scores.push_back(f.scores[k]);
    }
  }
  return out;
}

Metrics compute(std::span<const EvalFrame> frames, const std::vector<double>& thresholds,
                bool per_frame_sort, std::optional<double> score_threshold, bool with_ap) {
  Metrics m;
  const std::size_t nt = thresholds.size();
  std::vector<std::vector<Ranked>> ranked(nt);
  std::vector<std::size_t> tp_counted(nt, 0);
  std::size_t n_counted = 0;
  for (const EvalFrame& f : frames) {
    m.n_gt += f.gt.size();
    m.n_detections += f.detections.size();
    const std::vector<std::size_t> order = score_order(f);
    const std::vector<double> iou = core::bev_iou_matrix(f.detections, f.gt);
    auto counted = [&](std::size_t d) {
      return !score_threshold || f.scores.empty() || f.scores[d] >= *score_threshold;
    };
    for (std::size_t d : order) n_counted += counted(d) ? 1 : 0;
    for (std::size_t t = 0; t < nt; ++t) {
      const std::vector<char> tp = greedy_match(iou, f.gt.size(), order, thresholds[t]);
      for (std::size_t r = 0; r < order.size(); ++r) {
        const std::size_t d = order[r];
        if (counted(d)) tp_counted[t] += tp[r];
        if (with_ap) ranked[t].push_back({f.scores.empty() ? 0.0 : f.scores[d], tp[r]});
      }
    }
  }
  for (std::size_t t = 0; t < nt; ++t) {
    ThresholdResult r;
    r.iou_threshold = thresholds[t];
    r.tp = tp_counted[t];
    r.n_counted = n_counted;
    if (m.n_gt > 0) r.recall = static_cast<double>(r.tp) / static_cast<double>(m.n_gt);
    if (n_counted > 0) r.precision = static_cast<double>(r.tp) / static_cast<double>(n_counted);
    if (with_ap) {
      auto& v = ranked[t];
      if (!per_frame_sort) {
        std::stable_sort(v.begin(), v.end(),
                         [](const Ranked& a, const Ranked& b) { return a.score > b.score; });
      }
      std::vector<char> flags(v.size());
      for (std::size_t k = 0; k < v.size(); ++k) flags[k] = v[k].tp;
      r.ap = average_precision(flags, m.n_gt);
    }
    m.thresholds.push_back(r);
  }
  return m;
}

void validate_thresholds(const std::vector<double>& thresholds) {
  if (thresholds.empty())
    throw ConfigError("", "iou_thresholds", "at least one threshold is needed");
  for (std::size_t i = 0; i < thresholds.size(); ++i) {
    if (!(thresholds[i] > 0 && thresholds[i] <= 1)) {
      throw ConfigError("", fmt::format("iou_thresholds[{}]", i),
                        fmt::format("must be in (0, 1], got {}", thresholds[i]));
    }
  }
}

void validate_score_threshold(std::optional<double> s) {
  if (s && !std::isfinite(*s)) throw ConfigError("", "score_threshold", "must be a finite number");
}

}  // namespace

// Greedy matching of one frame at one IoU threshold (caluclate_tp_fp). `iou` is the row-major
// detection × gt matrix; returns TP flags in `order`.
std::vector<char> greedy_match(const std::vector<double>& iou, std::size_t n_gt,
                              const std::vector<std::size_t>& order, double threshold) {
  std::vector<char> taken(n_gt, 0);
  std::vector<char> tp;
  tp.reserve(order.size());
  for (std::size_t d : order) {
    // The best still-free ground truth; the first one on ties (OpenCOOD pops np.argmax from
    // the list of remaining boxes, which keeps their original order).
    std::size_t best = n_gt;
    double best_iou = -1.0;
    for (std::size_t g = 0; g < n_gt; ++g) {
      if (taken[g]) continue;
      const double v = iou[d * n_gt + g];
      if (v > best_iou) {
        best_iou = v;
        best = g;
      }
    }
    if (best == n_gt || best_iou < threshold) {
      tp.push_back(0);
    } else {
      tp.push_back(1);
      taken[best] = 1;
    }
  }
  return tp;
}

bool DistanceBand::contains(const core::Box3D& b) const {
  const double d = std::hypot(b.x, b.y);
  return d >= min_m && d < max_m;
}

std::vector<DistanceBand> default_bands() {
  return {{0.0, 30.0, "0-30m"},
          {30.0, 50.0, "30-50m"},
          {50.0, std::numeric_limits<double>::infinity(), "50m+"}};
}

const ThresholdResult* Metrics::find(double iou) const {
  for (const auto& t : thresholds)
    if (std::abs(t.iou_threshold - iou) < 1e-9) return &t;
  return nullptr;
}

void validate(const EvalOptions& options) {
  validate_thresholds(options.iou_thresholds);
  validate_score_threshold(options.score_threshold);
  for (std::size_t i = 0; i < options.bands.size(); ++i) {
    const auto& b = options.bands[i];
    if (!(b.min_m >= 0) || !(b.min_m < b.max_m)) {
      throw ConfigError("", fmt::format("bands[{}]", i),
                        fmt::format("need 0 <= min_m < max_m, got [{}, {})", b.min_m, b.max_m));
    }
  }
}

double voc_ap(std::span<const double> recall, std::span<const double> precision) {
  if (recall.size() != precision.size())
    throw Error("voc_ap: recall and precision differ in length");
  std::vector<double> mrec;
  std::vector<double> mpre;
  mrec.reserve(recall.size() + 2);
  mpre.reserve(recall.size() + 2);
  mrec.push_back(0.0);
  mpre.push_back(0.0);
  mrec.insert(mrec.end(), recall.begin(), recall.end());
  mpre.insert(mpre.end(), precision.begin(), precision.end());
  mrec.push_back(1.0);
  mpre.push_back(0.0);
  for (std::size_t i = mpre.size() - 1; i-- > 0;) mpre[i] = std::max(mpre[i], mpre[i + 1]);
  double ap = 0.0;
  for (std::size_t i = 1; i < mrec.size(); ++i) {
    if (mrec[i] != mrec[i - 1]) ap += (mrec[i] - mrec[i - 1]) * mpre[i];
  }
  return ap;
}

std::optional<double> average_precision(std::span<const char> tp, std::size_t n_gt) {
  if (n_gt == 0) return std::nullopt;
  std::vector<double> rec(tp.size()), prec(tp.size());
  std::size_t ctp = 0;
  for (std::size_t k = 0; k < tp.size(); ++k) {
    ctp += tp[k] ? 1 : 0;
    rec[k] = static_cast<double>(ctp) / static_cast<double>(n_gt);
    prec[k] = static_cast<double>(ctp) / static_cast<double>(k + 1);
  }
  return voc_ap(rec, prec);
}

EvalResult evaluate(std::span<const EvalFrame> frames, const EvalOptions& options) {
  validate(options);
  for (std::size_t i = 0; i < frames.size(); ++i)
    check_frame(frames[i], i, /*scores_required=*/true);
  EvalResult r;
  r.n_frames = frames.size();
  r.per_frame_sort = options.per_frame_sort;
  r.score_threshold = options.score_threshold;
  r.overall =
      compute(frames, options.iou_thresholds, options.per_frame_sort, options.score_threshold,
              /*with_ap=*/true);
  for (const auto& band : options.bands) {
    const std::vector<EvalFrame> sub = restrict_to_band(frames, band);
    r.bands.push_back({band, compute(sub, options.iou_thresholds, options.per_frame_sort,
                                     options.score_threshold, /*with_ap=*/true)});
  }
  return r;
}

Metrics label_quality(std::span<const EvalFrame> frames, const std::vector<double>& iou_thresholds,
                      std::optional<double> score_threshold) {
  validate_thresholds(iou_thresholds);
  validate_score_threshold(score_threshold);
  for (std::size_t i = 0; i < frames.size(); ++i)
    check_frame(frames[i], i, /*scores_required=*/false);
  return compute(frames, iou_thresholds, /*per_frame_sort=*/false, score_threshold,
                 /*with_ap=*/false);
}

}  // namespace lde::eval
