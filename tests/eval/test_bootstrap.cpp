#include <gtest/gtest.h>

#include <random>

#include "lde/core/error.hpp"
#include "lde/eval/bootstrap.hpp"

namespace lde::eval {
namespace {

using core::Box3D;

Box3D car(double x, double y) { return {x, y, -1.0, 4.0, 2.0, 1.5, 0.0}; }

// A random split: `frames` frames in sequences of 5, GT cars on a line, detections hitting each
// with probability `hit` (IoU 1) or shifted 2 m (IoU 1/3), plus false alarms.
std::vector<EvalFrame> scene(std::uint64_t seed, double hit, std::size_t frames = 40) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<EvalFrame> out(frames);
  for (auto& f : out) {
    for (int k = 0; k < 6; ++k) {
      f.gt.push_back(car(10.0 * k, 0));
      if (u(rng) < 0.9) {
        f.detections.push_back(u(rng) < hit ? car(10.0 * k, 0) : car(10.0 * k + 2, 0));
        f.scores.push_back(u(rng));
      }
    }
    f.detections.push_back(car(0, 30));
    f.scores.push_back(u(rng) * 0.5);
  }
  return out;
}

std::vector<std::string> sequences(std::size_t n) {
  std::vector<std::string> c;
  for (std::size_t i = 0; i < n; ++i) c.push_back("seq" + std::to_string(i / 5));
  return c;
}

std::vector<MatchedFrame> matched(const std::vector<EvalFrame>& frames) {
  std::vector<MatchedFrame> m;
  for (const auto& f : frames) m.push_back(match_frame(f, {0.3, 0.5}));
  return m;
}

TEST(Bootstrap, PooledApOverAllFramesEqualsEvaluate) {
  const auto frames = scene(1, 0.7);
  const auto m = matched(frames);
  std::vector<const MatchedFrame*> all;
  for (const auto& f : m) all.push_back(&f);
  EvalOptions o;
  o.iou_thresholds = {0.3, 0.5};
  o.bands.clear();
  const EvalResult r = evaluate(frames, o);
  EXPECT_DOUBLE_EQ(*pooled_ap(all, 0), *r.overall.thresholds[0].ap);
  EXPECT_DOUBLE_EQ(*pooled_ap(all, 1), *r.overall.thresholds[1].ap);
  EXPECT_LT(*pooled_ap(all, 1), *pooled_ap(all, 0));  // the 2 m shifts pass 0.3 only
}

TEST(Bootstrap, MultiplicityCountsAFrameTwice) {
  const auto m = matched(scene(2, 0.5, 2));
  const std::vector<const MatchedFrame*> twice{&m[0], &m[0]};
  const std::vector<const MatchedFrame*> once{&m[0]};
  // Duplicating every frame leaves AP unchanged only up to tie order; the GT count doubles with it.
  EXPECT_NEAR(*pooled_ap(twice, 1), *pooled_ap(once, 1), 0.05);
  EXPECT_FALSE(pooled_ap(std::vector<const MatchedFrame*>{}, 0).has_value());
}

TEST(Bootstrap, ARealGapHasAnIntervalAboveZeroAndNoGapStraddlesIt) {
  const std::size_t n = 60;
  const auto better = matched(scene(3, 0.95, n));
  const auto worse = matched(scene(4, 0.4, n));
  const auto same = matched(scene(5, 0.95, n));
  BootstrapOptions o;
  o.replicates = 400;
  const auto gap = paired_bootstrap({better}, {worse}, sequences(n), 1, o);
  EXPECT_GT(gap.difference, 0.2);
  EXPECT_GT(gap.low, 0.0);
  EXPECT_GE(gap.high, gap.difference);
  EXPECT_EQ(gap.clusters, 12u);
  const auto none = paired_bootstrap({better}, {same}, sequences(n), 1, o);
  EXPECT_LT(none.low, 0.0);
  EXPECT_GT(none.high, 0.0);
  // A method against itself: exactly zero in every replicate.
  const auto self = paired_bootstrap({better}, {better}, sequences(n), 1, o);
  EXPECT_EQ(self.low, 0.0);
  EXPECT_EQ(self.high, 0.0);
  // Seeded: the same interval again.
  const auto again = paired_bootstrap({better}, {worse}, sequences(n), 1, o);
  EXPECT_EQ(again.low, gap.low);
}

TEST(Bootstrap, SeedsAreAveraged) {
  const std::size_t n = 20;
  const auto a1 = matched(scene(6, 0.9, n)), a2 = matched(scene(7, 0.5, n)), b = matched(scene(8, 0.7, n));
  std::vector<const MatchedFrame*> p1, p2, pb;
  for (std::size_t i = 0; i < n; ++i) {
    p1.push_back(&a1[i]);
    p2.push_back(&a2[i]);
    pb.push_back(&b[i]);
  }
  const double expect = (*pooled_ap(p1, 1) + *pooled_ap(p2, 1)) / 2 - *pooled_ap(pb, 1);
  BootstrapOptions o;
  o.replicates = 10;
  EXPECT_NEAR(paired_bootstrap({a1, a2}, {b}, sequences(n), 1, o).difference, expect, 1e-12);
}

TEST(Bootstrap, MismatchedInputsAreErrors) {
  const auto a = matched(scene(9, 0.9, 10));
  const auto b = matched(scene(10, 0.9, 9));
  EXPECT_THROW(paired_bootstrap({a}, {b}, sequences(10), 1), Error);
  EXPECT_THROW(paired_bootstrap({a}, {}, sequences(10), 1), Error);
  BootstrapOptions o;
  o.replicates = 0;
  EXPECT_THROW(paired_bootstrap({a}, {a}, sequences(10), 1, o), ConfigError);
  EvalFrame f;
  f.detections = {car(0, 0)};
  EXPECT_THROW(match_frame(f, {0.5}), DataError);
}

}  // namespace
}  // namespace lde::eval
