#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "lde/core/error.hpp"
#include "lde/eval/ap.hpp"

namespace lde::eval {
namespace {

using core::Box3D;

Box3D car(double x, double y, double yaw = 0.0) { return {x, y, -1.0, 4.0, 2.0, 1.5, yaw}; }

const ThresholdResult& at(const Metrics& m, double iou) {
  const ThresholdResult* r = m.find(iou);
  EXPECT_NE(r, nullptr) << iou;
  static const ThresholdResult kNone;
  return r ? *r : kNone;
}

// The hand-computed case. Boxes are 4 m × 2 m, yaw 0, so shifted IoUs are exact:
//   shift 1 m along x: inter 3·2 = 6, union 8 + 8 − 6 = 10 → IoU 0.6
//   shift 2 m along x: inter 2·2 = 4, union 12 → IoU 1/3
// Frame A: GT g1 (10, 0), g2 (20, 5). d1 0.90 = g1 (IoU 1); d2 0.80 at (40, 0) (no GT);
//          d3 0.70 = g2 shifted 1 m (IoU 0.6).
// Frame B: GT g3 (5, 5), g4 (60, 10) (missed). d4 0.95 = g3 shifted 2 m (IoU 1/3).
// n_gt = 4.
std::vector<EvalFrame> hand_case() {
  EvalFrame a, b;
  a.gt = {car(10, 0), car(20, 5)};
  a.detections = {car(10, 0), car(40, 0), car(21, 5)};
  a.scores = {0.90, 0.80, 0.70};
  b.gt = {car(5, 5), car(60, 10)};
  b.detections = {car(7, 5)};
  b.scores = {0.95};
  return {a, b};
}

TEST(Ap, PerfectPredictionsGiveOne) {
  std::vector<EvalFrame> frames(3);
  for (int f = 0; f < 3; ++f) {
    for (int i = 0; i < 4 + f; ++i) {
      const Box3D b = car(8.0 * i - 10, 3.0 * f + 0.5 * i, 0.37 * i - 1.1);
      frames[f].gt.push_back(b);
      frames[f].detections.push_back(b);
      frames[f].scores.push_back(0.1 + 0.05 * i + 0.01 * f);
    }
  }
  for (bool per_frame : {false, true}) {
    EvalOptions opt;
    opt.per_frame_sort = per_frame;
    const EvalResult r = evaluate(frames, opt);
    EXPECT_EQ(r.overall.n_gt, 15u);
    for (const auto& t : r.overall.thresholds) {
      ASSERT_TRUE(t.ap.has_value());
      EXPECT_DOUBLE_EQ(*t.ap, 1.0) << t.iou_threshold;
      EXPECT_DOUBLE_EQ(*t.recall, 1.0);
      EXPECT_DOUBLE_EQ(*t.precision, 1.0);
    }
  }
}

TEST(Ap, HandComputedGlobalSort) {
  // Global order: d4 .95, d1 .90, d2 .80, d3 .70.
  // IoU 0.3: T T F T → cum TP 1 2 2 3; recall .25 .5 .5 .75; precision 1 1 2/3 3/4.
  //   envelope (right to left) over [0, 1, 1, 2/3, .75, 0] = [1, 1, 1, .75, .75, 0]
  //   AP = .25·1 + .25·1 + .25·.75 = 0.6875
  // IoU 0.5: F T F T → cum TP 0 1 1 2; recall 0 .25 .25 .5; precision 0 .5 1/3 .5
  //   envelope .5 up to recall .5 → AP = .25·.5 + .25·.5 = 0.25
  // IoU 0.7: F T F F → recall 0 .25 .25 .25; precision 0 .5 1/3 .25 → AP = .25·.5 = 0.125
  const EvalResult r = evaluate(hand_case());
  EXPECT_FALSE(r.per_frame_sort);
  EXPECT_EQ(r.n_frames, 2u);
  EXPECT_EQ(r.overall.n_gt, 4u);
  EXPECT_EQ(r.overall.n_detections, 4u);
  EXPECT_NEAR(*at(r.overall, 0.3).ap, 0.6875, 1e-12);
  EXPECT_NEAR(*at(r.overall, 0.5).ap, 0.25, 1e-12);
  EXPECT_NEAR(*at(r.overall, 0.7).ap, 0.125, 1e-12);
  // Recall / precision over every detection: TP 3, 2, 1 of 4 GT and 4 detections.
  EXPECT_EQ(at(r.overall, 0.3).tp, 3u);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.3).recall, 0.75);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.3).precision, 0.75);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.5).recall, 0.5);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.7).precision, 0.25);
}

TEST(Ap, PerFrameSortDiffersWhereOrderMatters) {
  // Per-frame order (A then B): d1 .90, d2 .80, d3 .70, d4 .95.
  // IoU 0.3: T F T T → recall .25 .25 .5 .75; precision 1 .5 2/3 .75
  //   envelope [1, 1, .75, .75, .75, 0] → AP = .25·1 + .25·.75 + .25·.75 = 0.625 (global: 0.6875)
  // IoU 0.5: T F T F → recall .25 .25 .5 .5; precision 1 .5 2/3 .5
  //   envelope [1, 1, 2/3, 2/3, .5, 0] → AP = .25·1 + .25·2/3 = 5/12 (global: 0.25)
  EvalOptions opt;
  opt.per_frame_sort = true;
  const EvalResult r = evaluate(hand_case(), opt);
  EXPECT_TRUE(r.per_frame_sort);
  EXPECT_NEAR(*at(r.overall, 0.3).ap, 0.625, 1e-12);
  EXPECT_NEAR(*at(r.overall, 0.5).ap, 5.0 / 12.0, 1e-12);
  EXPECT_NEAR(*at(r.overall, 0.7).ap, 0.25, 1e-12);  // T F F F → .25·1
  // The sort mode does not change recall/precision (a set property).
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.3).recall, 0.75);
}

TEST(Ap, DistanceBandsRestrictBothSides) {
  const EvalResult r = evaluate(hand_case());
  ASSERT_EQ(r.bands.size(), 3u);
  // 0–30 m: g1, g2, g3 and d4, d1, d3 (d2 at 40 m is out). IoU .3: T T T → AP 1.
  const Metrics& near = r.bands[0].metrics;
  EXPECT_EQ(r.bands[0].band.name, "0-30m");
  EXPECT_EQ(near.n_gt, 3u);
  EXPECT_EQ(near.n_detections, 3u);
  EXPECT_NEAR(*at(near, 0.3).ap, 1.0, 1e-12);
  // IoU .5: F T T → recall 0 1/3 2/3; precision 0 .5 2/3 → AP = 1/3·2/3 + 1/3·2/3 = 4/9.
  EXPECT_NEAR(*at(near, 0.5).ap, 4.0 / 9.0, 1e-12);
  // 30–50 m: no GT, one detection: AP undefined, precision 0.
  const Metrics& mid = r.bands[1].metrics;
  EXPECT_EQ(mid.n_gt, 0u);
  EXPECT_FALSE(at(mid, 0.3).ap.has_value());
  EXPECT_FALSE(at(mid, 0.3).recall.has_value());
  EXPECT_DOUBLE_EQ(*at(mid, 0.3).precision, 0.0);
  // 50 m+: g4 only, no detection: AP 0, recall 0, precision undefined.
  const Metrics& far = r.bands[2].metrics;
  EXPECT_EQ(far.n_gt, 1u);
  EXPECT_DOUBLE_EQ(*at(far, 0.3).ap, 0.0);
  EXPECT_DOUBLE_EQ(*at(far, 0.3).recall, 0.0);
  EXPECT_FALSE(at(far, 0.3).precision.has_value());
}

TEST(Ap, BandBoundariesAreHalfOpen) {
  const DistanceBand b{30.0, 50.0, "30-50m"};
  EXPECT_TRUE(b.contains(car(30.0, 0.0)));
  EXPECT_FALSE(b.contains(car(50.0, 0.0)));
  EXPECT_TRUE(b.contains(car(0.0, -49.999)));
  EXPECT_TRUE(b.contains(car(-30.0, 40.0 - 1e-9)));  // distance just under 50
}

TEST(Ap, ZeroGroundTruthAndZeroDetections) {
  std::vector<EvalFrame> none(2);
  none[0].detections = {car(1, 1)};
  none[0].scores = {0.5};
  const EvalResult r = evaluate(none);
  for (const auto& t : r.overall.thresholds) {
    EXPECT_FALSE(t.ap.has_value());
    EXPECT_FALSE(t.recall.has_value());
    EXPECT_DOUBLE_EQ(*t.precision, 0.0);
  }
  std::vector<EvalFrame> no_det(1);
  no_det[0].gt = {car(1, 1), car(9, 1)};
  const EvalResult r2 = evaluate(no_det);
  EXPECT_DOUBLE_EQ(*at(r2.overall, 0.5).ap, 0.0);
  EXPECT_DOUBLE_EQ(*at(r2.overall, 0.5).recall, 0.0);
  EXPECT_FALSE(at(r2.overall, 0.5).precision.has_value());
  const EvalResult r3 = evaluate(std::vector<EvalFrame>{});
  EXPECT_EQ(r3.n_frames, 0u);
  EXPECT_FALSE(at(r3.overall, 0.3).ap.has_value());
}

TEST(Ap, GreedyMatchingTakesTheBestFreeGroundTruth) {
  // gA (0, 0) and gB (3, 0). d1 (score .9) at (1, 0): IoU 0.6 with gA (shift 1), 1/3 with gB
  //   (shift 2). d1 takes gA (0.6).
  // d2 (score .8) at (0.2, 0): IoU with gA 3.8·2/(16 − 7.6) = 7.6/8.4 ≈ 0.905, but gA is taken;
  //   with gB: shift 2.8 → inter 1.2·2 = 2.4, union 13.6 → 0.176 → FP at 0.3.
  // A globally optimal assignment would give d2 → gA and d1 → gB (1/3): greedy does not.
  EvalFrame f;
  f.gt = {car(0, 0), car(3, 0)};
  f.detections = {car(0.2, 0), car(1, 0)};
  f.scores = {0.8, 0.9};
  EvalOptions opt;
  opt.bands.clear();
  opt.iou_thresholds = {0.3, 0.5};
  const EvalResult r = evaluate(std::vector<EvalFrame>{f}, opt);
  // IoU .3: d1 T, d2 F → recall .5 .5; precision 1 .5 → AP .5
  EXPECT_NEAR(*at(r.overall, 0.3).ap, 0.5, 1e-12);
  EXPECT_EQ(at(r.overall, 0.3).tp, 1u);
  EXPECT_NEAR(*at(r.overall, 0.5).ap, 0.5, 1e-12);
  EXPECT_TRUE(r.bands.empty());
}

TEST(Ap, EachGroundTruthMatchedOnce) {
  EvalFrame f;
  f.gt = {car(10, 10)};
  f.detections = {car(10, 10), car(10, 10), car(10, 10)};
  f.scores = {0.3, 0.9, 0.6};
  const EvalResult r = evaluate(std::vector<EvalFrame>{f});
  // T F F → AP = 1 · 1 (recall reaches 1 at rank 1); precision over the set 1/3.
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.7).ap, 1.0);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.7).precision, 1.0 / 3.0);
}

TEST(Ap, TiesInScoreKeepFrameOrder) {
  // Two frames, one detection each with the same score: frame 0's is a FP, frame 1's a TP.
  // Stable ranking: F T → recall 0 .5, precision 0 .5 → AP = .5·.5 = .25 (T F would give .5).
  std::vector<EvalFrame> frames(2);
  frames[0].gt = {car(0, 0)};
  frames[0].detections = {car(20, 0)};
  frames[0].scores = {0.5};
  frames[1].gt = {car(0, 0)};
  frames[1].detections = {car(0, 0)};
  frames[1].scores = {0.5};
  EXPECT_DOUBLE_EQ(*at(evaluate(frames).overall, 0.5).ap, 0.25);
  std::swap(frames[0], frames[1]);
  EXPECT_DOUBLE_EQ(*at(evaluate(frames).overall, 0.5).ap, 0.5);
}

TEST(Ap, ScoreThresholdAppliesToRecallPrecisionOnly) {
  EvalOptions opt;
  opt.score_threshold = 0.85;  // counts d4 (.95) and d1 (.90)
  const EvalResult r = evaluate(hand_case(), opt);
  EXPECT_NEAR(*at(r.overall, 0.3).ap, 0.6875, 1e-12);  // AP unchanged
  EXPECT_EQ(at(r.overall, 0.3).n_counted, 2u);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.3).recall, 0.5);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.3).precision, 1.0);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.5).recall, 0.25);
  EXPECT_DOUBLE_EQ(*at(r.overall, 0.5).precision, 0.5);
}

TEST(LabelQuality, UnscoredLabelsCountInInputOrder) {
  EvalFrame f;
  f.gt = {car(0, 0), car(10, 0), car(20, 0)};
  f.detections = {car(0.5, 0), car(10, 0), car(30, 0), car(20, 0.2)};  // no scores
  const Metrics m = label_quality(std::vector<EvalFrame>{f});
  ASSERT_EQ(m.thresholds.size(), 2u);
  // shift .5: inter 3.5·2 = 7, union 9 → .778; shift .2 across: inter 4·1.8 = 7.2, union 8.8 → .818
  EXPECT_EQ(at(m, 0.3).tp, 3u);
  EXPECT_DOUBLE_EQ(*at(m, 0.5).recall, 1.0);
  EXPECT_DOUBLE_EQ(*at(m, 0.5).precision, 0.75);
  const Metrics strict = label_quality(std::vector<EvalFrame>{f}, {0.8});
  EXPECT_EQ(at(strict, 0.8).tp, 2u);  // the .778 one fails
}

TEST(Ap, VocApMatchesTheEnvelopeDefinition) {
  // Curve with a dip: recall .2 .4 .4 .6, precision 1 1 .5 .6 → envelope 1 1 .6 .6 →
  // AP = .2 + .2 + .2·.6 = 0.52
  const std::vector<double> rec{0.2, 0.4, 0.4, 0.6}, prec{1.0, 1.0, 0.5, 0.6};
  EXPECT_NEAR(voc_ap(rec, prec), 0.52, 1e-12);
  EXPECT_DOUBLE_EQ(voc_ap({}, {}), 0.0);
  EXPECT_FALSE(average_precision({}, 0).has_value());
  EXPECT_DOUBLE_EQ(*average_precision({}, 3), 0.0);
  const std::vector<char> tp{1, 0, 1};
  // recall 1/2 1/2 1; precision 1 .5 2/3 → envelope 1 2/3 2/3 → AP = .5 + .5·2/3
  EXPECT_NEAR(*average_precision(tp, 2), 0.5 + 1.0 / 3.0, 1e-12);
}

TEST(Ap, BadInputRaises) {
  std::vector<EvalFrame> frames = hand_case();
  frames[1].scores.clear();
  try {
    (void)evaluate(frames);
    FAIL();
  } catch (const DataError& e) {
    EXPECT_EQ(e.field(), "frames[1].scores");
  }
  frames = hand_case();
  frames[0].scores.pop_back();
  EXPECT_THROW((void)evaluate(frames), DataError);
  frames = hand_case();
  frames[0].scores[1] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW((void)evaluate(frames), DataError);
  EvalOptions opt;
  opt.iou_thresholds = {0.5, 0.0};
  EXPECT_THROW((void)evaluate(hand_case(), opt), ConfigError);
  opt = {};
  opt.bands = {{50, 30, "bad"}};
  EXPECT_THROW((void)evaluate(hand_case(), opt), ConfigError);
  opt = {};
  opt.score_threshold = std::numeric_limits<double>::infinity();
  EXPECT_THROW((void)evaluate(hand_case(), opt), ConfigError);
}

}  // namespace
}  // namespace lde::eval
