#include "lde/eval/bootstrap.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <random>

#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"

namespace lde::eval {

MatchedFrame match_frame(const EvalFrame& f, const std::vector<double>& thresholds) {
  if (f.scores.size() != f.detections.size()) {
    throw DataError("evaluation", "scores",
                    fmt::format("{} scores for {} detections", f.scores.size(), f.detections.size()));
  }
  for (double s : f.scores) {
    if (!std::isfinite(s)) throw DataError("evaluation", "scores", "score is not finite");
  }
  // The order and matching of `evaluate`.
  std::vector<std::size_t> order(f.detections.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return f.scores[a] > f.scores[b]; });
  const std::vector<double> iou = core::bev_iou_matrix(f.detections, f.gt);
  MatchedFrame m;
  m.n_gt = f.gt.size();
  for (std::size_t d : order) m.scores.push_back(f.scores[d]);
  for (double threshold : thresholds) m.tp.push_back(greedy_match(iou, m.n_gt, order, threshold));
  return m;
}

std::optional<double> pooled_ap(std::span<const MatchedFrame* const> frames, std::size_t t) {
  struct Ranked {
    double score;
    char tp;
  };
  std::vector<Ranked> ranked;
  std::size_t n_gt = 0;
  for (const MatchedFrame* f : frames) {
    n_gt += f->n_gt;
    if (t >= f->tp.size()) throw Error(fmt::format("pooled_ap: threshold index {} not matched", t));
    for (std::size_t k = 0; k < f->scores.size(); ++k) ranked.push_back({f->scores[k], f->tp[t][k]});
  }
  std::stable_sort(ranked.begin(), ranked.end(), [](const Ranked& a, const Ranked& b) { return a.score > b.score; });
  std::vector<char> flags(ranked.size());
  for (std::size_t k = 0; k < ranked.size(); ++k) flags[k] = ranked[k].tp;
  return average_precision(flags, n_gt);
}

namespace {

// Mean over seeds of the pooled AP of the frames `pick` (indices, with repetition).
std::optional<double> mean_ap(const std::vector<std::vector<MatchedFrame>>& seeds,
                              const std::vector<std::size_t>& pick, std::size_t t) {
  double sum = 0;
  std::vector<const MatchedFrame*> frames(pick.size());
  for (const auto& s : seeds) {
    for (std::size_t k = 0; k < pick.size(); ++k) frames[k] = &s[pick[k]];
    const auto ap = pooled_ap(frames, t);
    if (!ap) return std::nullopt;
    sum += *ap;
  }
  return sum / static_cast<double>(seeds.size());
}

}  // namespace

BootstrapInterval paired_bootstrap(const std::vector<std::vector<MatchedFrame>>& a,
                                   const std::vector<std::vector<MatchedFrame>>& b,
                                   const std::vector<std::string>& cluster, std::size_t t,
                                   const BootstrapOptions& o) {
  if (a.empty() || b.empty()) throw Error("paired_bootstrap: a method without runs");
  const std::size_t n = cluster.size();
  if (n == 0) throw Error("paired_bootstrap: no frames");
  for (const auto* side : {&a, &b}) {
    for (const auto& s : *side) {
      if (s.size() != n) throw Error(fmt::format("paired_bootstrap: {} frames for {} cluster names", s.size(), n));
    }
  }
  if (o.replicates < 1) throw ConfigError("", "bootstrap.replicates", "must be >= 1");
  if (!(o.confidence > 0 && o.confidence < 1)) throw ConfigError("", "bootstrap.confidence", "must be in (0, 1)");
  // Frames per cluster, clusters in order of first appearance.
  std::map<std::string, std::size_t> id;
  std::vector<std::vector<std::size_t>> members;
  for (std::size_t i = 0; i < n; ++i) {
    auto [it, fresh] = id.emplace(cluster[i], members.size());
    if (fresh) members.emplace_back();
    members[it->second].push_back(i);
  }
  std::vector<std::size_t> all(n);
  std::iota(all.begin(), all.end(), 0);
  BootstrapInterval r;
  r.clusters = members.size();
  const auto da = mean_ap(a, all, t), db = mean_ap(b, all, t);
  if (!da || !db) throw Error("paired_bootstrap: the frames have no ground truth");
  r.difference = *da - *db;

  std::mt19937_64 rng(o.seed);
  std::uniform_int_distribution<std::size_t> draw(0, members.size() - 1);
  std::vector<double> diffs;
  diffs.reserve(o.replicates);
  int attempts = 0;
  while (static_cast<int>(diffs.size()) < o.replicates) {
    if (++attempts > 100 * o.replicates) throw Error("paired_bootstrap: resamples keep lacking ground truth");
    std::vector<std::size_t> pick;
    for (std::size_t c = 0; c < members.size(); ++c) {
      const auto& m = members[draw(rng)];
      pick.insert(pick.end(), m.begin(), m.end());
    }
    const auto ra = mean_ap(a, pick, t), rb = mean_ap(b, pick, t);
    if (!ra || !rb) continue;
    diffs.push_back(*ra - *rb);
  }
  std::sort(diffs.begin(), diffs.end());
  const double alpha = (1.0 - o.confidence) / 2.0;
  auto quantile = [&](double q) {
    const double pos = q * static_cast<double>(diffs.size() - 1);
    const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
    const std::size_t hi = std::min(lo + 1, diffs.size() - 1);
    return diffs[lo] + (pos - static_cast<double>(lo)) * (diffs[hi] - diffs[lo]);
  };
  r.low = quantile(alpha);
  r.high = quantile(1.0 - alpha);
  r.replicates = o.replicates;
  return r;
}

}  // namespace lde::eval
