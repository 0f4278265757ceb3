#pragma once
// Paired cluster bootstrap of AP differences (docs/evaluation.md#paired-bootstrap-intervals):
// how sure is "method A beats method B" on one test split? Frames of a sequence are correlated
// (10 Hz), so whole sequences are resampled with replacement; both methods are scored on the same
// resampled frames (paired). The paper reports no intervals; the experiment report shows one
// beside every Table I difference.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "lde/eval/ap.hpp"

namespace lde::eval {

/// One frame's detections after greedy matching, ready to be pooled with other frames: the scores
/// in the frame's rank order and, per IoU threshold, the TP flag of each.
struct MatchedFrame {
  std::size_t n_gt = 0;
  std::vector<double> scores;         // descending (ties in input order)
  std::vector<std::vector<char>> tp;  // [threshold][rank]
};

/// Matches one frame at each threshold exactly as `evaluate` does. DataError for missing or
/// non-finite scores.
MatchedFrame match_frame(const EvalFrame& frame, const std::vector<double>& iou_thresholds);

/// AP at threshold `t` (an index into the thresholds the frames were matched at) of the frames
/// taken with multiplicity: frames[k] counted once per occurrence. Global sort across frames, as
/// `evaluate` (so pooled_ap over every frame once equals evaluate's AP). nullopt without ground
/// truth.
std::optional<double> pooled_ap(std::span<const MatchedFrame* const> frames, std::size_t t);

struct BootstrapOptions {
  int replicates = 1000;
  std::uint64_t seed = 0;
  double confidence = 0.95;  // two-sided percentile interval
};

struct BootstrapInterval {
  double difference = 0;  // on the frames as they are: mean over seeds of AP(A) − AP(B)
  double low = 0, high = 0;  // percentile interval of the resampled differences
  int replicates = 0;
  std::size_t clusters = 0;  // sequences resampled
};

/// The AP difference A − B at threshold `t` with a paired cluster-bootstrap interval. a[s][i] and
/// b[s][i] are frame i of seed s (seeds may differ in count between A and B: each side's AP is
/// the mean over its seeds); cluster[i] names the sequence of frame i. Replicates whose resample
/// has no ground truth are drawn again. Throws Error when the frame counts disagree or there are
/// no frames.
BootstrapInterval paired_bootstrap(const std::vector<std::vector<MatchedFrame>>& a,
                                   const std::vector<std::vector<MatchedFrame>>& b,
                                   const std::vector<std::string>& cluster, std::size_t t,
                                   const BootstrapOptions& options = {});

}  // namespace lde::eval
