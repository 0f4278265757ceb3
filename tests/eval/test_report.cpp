#include <gtest/gtest.h>

#include "lde/eval/report.hpp"

namespace lde::eval {
namespace {

core::Box3D car(double x, double y) { return {x, y, -1.0, 4.0, 2.0, 1.5, 0.0}; }

TEST(Report, JsonKeysAndUndefinedValues) {
  // One frame: a GT at 10 m found exactly, a FP at 40 m (band without GT), nothing beyond 50 m.
  EvalFrame f;
  f.gt = {car(10, 0)};
  f.detections = {car(10, 0), car(40, 0)};
  f.scores = {0.9, 0.4};
  EvalOptions opt;
  opt.per_frame_sort = true;
  const EvalResult r = evaluate(std::vector<EvalFrame>{f}, opt);
  const auto j = to_json(r, {{"visible_to", "learner"}});
  EXPECT_EQ(j["format"], "lde-eval");
  EXPECT_EQ(j["protocol"]["sort"], "per-frame");
  EXPECT_EQ(j["protocol"]["visible_to"], "learner");
  EXPECT_TRUE(j["protocol"]["score_threshold"].is_null());
  EXPECT_EQ(j["frames"], 1);
  EXPECT_DOUBLE_EQ(j["ap30"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(j["ap70"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(j["precision50"].get<double>(), 0.5);
  EXPECT_EQ(j["tp50"], 1);
  ASSERT_EQ(j["bands"].size(), 3u);
  EXPECT_EQ(j["bands"][1]["name"], "30-50m");
  EXPECT_TRUE(j["bands"][1]["ap50"].is_null());  // no GT: undefined, not 0
  EXPECT_TRUE(j["bands"][1]["recall50"].is_null());
  EXPECT_DOUBLE_EQ(j["bands"][1]["precision50"].get<double>(), 0.0);
  EXPECT_TRUE(j["bands"][2]["max_m"].is_null());  // 50 m+
  EXPECT_TRUE(j["bands"][2]["precision30"].is_null());

  const std::string table = format_table(r);
  EXPECT_NE(table.find("AP@0.3"), std::string::npos) << table;
  EXPECT_NE(table.find("100.00"), std::string::npos) << table;
  EXPECT_NE(table.find("n/a"), std::string::npos) << table;
  EXPECT_NE(table.find("per-frame"), std::string::npos) << table;
  EXPECT_EQ(threshold_key(0.7), "70");
  EXPECT_EQ(threshold_key(0.25), "25");
}

TEST(Report, LabelQualityHasRecallAndPrecisionButNoAp) {
  // Two labels, one on the GT, one false; no scores (a label set in file order).
  EvalFrame f;
  f.gt = {car(10, 0)};
  f.detections = {car(10, 0), car(30, 5)};
  const LabelQualityResult q = evaluate_labels(std::vector<EvalFrame>{f}, std::nullopt, false);
  const auto j = to_json(q, {{"class", "vehicle"}});
  EXPECT_EQ(j["format"], "lde-label-quality");
  EXPECT_EQ(j["protocol"]["class"], "vehicle");
  EXPECT_EQ(j["protocol"]["label_quality"], "labels in file order (no scores)");
  EXPECT_EQ(j["frames"], 1);
  EXPECT_TRUE(j["score_threshold"].is_null());
  EXPECT_DOUBLE_EQ(j["recall50"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(j["precision30"].get<double>(), 0.5);
  EXPECT_FALSE(j.contains("ap30"));
  EXPECT_FALSE(j.contains("ap50"));
  const std::string text = format_label_quality(q);
  EXPECT_NE(text.find("2 labels, 1 ground-truth objects"), std::string::npos) << text;
  EXPECT_NE(text.find("IoU 0.5: recall 100.00  precision  50.00"), std::string::npos) << text;
  EXPECT_NE(text.find("file order"), std::string::npos) << text;
}

}  // namespace
}  // namespace lde::eval
