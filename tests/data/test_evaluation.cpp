// data/evaluation: the learner's ground truth as a detections set, predictions paired with ground
// truth, and eval frames of predictions on dataset frames. `lde eval` runs them end to end
// (tests/cli/eval_smoke.sh); these test the rules directly.
#include <gtest/gtest.h>

#include <numbers>

#include "lde/core/error.hpp"
#include "lde/data/evaluation.hpp"

namespace lde::data {
namespace {

io::Detection det(double x, double y, std::optional<double> score, std::string cls = "vehicle") {
  io::Detection d;
  d.box = core::Box3D{x, y, -0.8, 4.2, 1.8, 1.5, 0.3};
  d.score = score;
  d.cls = std::move(cls);
  return d;
}

io::FrameDetections frame(std::string seq, int index, std::vector<io::Detection> boxes) {
  io::FrameDetections f;
  f.sequence = std::move(seq);
  f.index = index;
  f.boxes = std::move(boxes);
  return f;
}

/// Ground truth of two frames: (s0, 3) with a vehicle and a pedestrian, (s1, 0) with one vehicle.
io::DetectionSet two_gt_frames() {
  io::DetectionSet gt;
  gt.frames.push_back(
      frame("s0", 3, {det(5.5, -2.25, std::nullopt), det(9.0, 1.0, std::nullopt, "pedestrian")}));
  gt.frames.push_back(frame("s1", 0, {det(-12.0, 7.5, std::nullopt)}));
  return gt;
}

TEST(PairFrames, OneEvalFramePerGtFrameInGtOrder) {
  io::DetectionSet pred;
  pred.frames.push_back(frame("s1", 0, {det(-12.1, 7.4, 0.9), det(20.0, 3.0, 0.4)}));
  const PairingResult r = pair_frames(pred, "pred.json", two_gt_frames(), "gt.json", {});
  ASSERT_EQ(r.frames.size(), 2u);
  // (s0, 3) has no prediction entry: no detections, its GT vehicle only.
  EXPECT_TRUE(r.frames[0].detections.empty());
  ASSERT_EQ(r.frames[0].gt.size(), 1u);
  EXPECT_DOUBLE_EQ(r.frames[0].gt[0].x, 5.5);
  ASSERT_EQ(r.frames[1].detections.size(), 2u);
  EXPECT_EQ(r.frames[1].scores, (std::vector<double>{0.9, 0.4}));
  EXPECT_DOUBLE_EQ(r.frames[1].detections[0].x, -12.1);
  EXPECT_EQ(r.frames_without_predictions, 1u);
  EXPECT_EQ(r.ignored_other_class, 1u);  // the GT pedestrian
  EXPECT_EQ(r.dropped_out_of_range, 0u);
  EXPECT_TRUE(r.scored);
}

TEST(PairFrames, PredictionFrameAbsentFromTheGtIsADataErrorNamingIt) {
  io::DetectionSet pred;
  pred.frames.push_back(frame("s0", 3, {}));
  pred.frames.push_back(frame("s7", 12, {det(1, 2, 0.5)}));
  try {
    (void)pair_frames(pred, "pred.json", two_gt_frames(), "gt.json", {});
    FAIL() << "no error";
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), "pred.json");
    EXPECT_EQ(e.field(), "frames[1]");
    EXPECT_NE(std::string(e.what()).find("frame (s7, 12) is not in the ground truth gt.json"),
              std::string::npos)
        << e.what();
  }
}

TEST(PairFrames, PredictionsOutsideTheRangeAreDroppedAndCounted) {
  io::DetectionSet pred;
  // x_max is exclusive: 40.0 is outside, 39.99 inside; y below y_min is outside.
  pred.frames.push_back(
      frame("s0", 3, {det(39.99, 0, 0.8), det(40.0, 0, 0.7), det(1, -20.5, 0.6), det(2, 3, 0.5)}));
  PairingOptions o;
  o.range = core::BevRange{-40.0, 40.0, -20.0, 20.0};
  const PairingResult r = pair_frames(pred, "pred.json", two_gt_frames(), "gt.json", o);
  EXPECT_EQ(r.dropped_out_of_range, 2u);
  ASSERT_EQ(r.frames[0].detections.size(), 2u);
  EXPECT_EQ(r.frames[0].scores, (std::vector<double>{0.8, 0.5}));
  // Without a range every prediction is kept.
  EXPECT_EQ(
      pair_frames(pred, "pred.json", two_gt_frames(), "gt.json", {}).frames[0].detections.size(),
      4u);
}

TEST(PairFrames, OtherClassesAreIgnoredOnBothSides) {
  io::DetectionSet pred;
  pred.frames.push_back(frame(
      "s0", 3, {det(9.0, 1.0, 0.9, "pedestrian"), det(5.4, -2.2, 0.8), det(0, 0, 0.3, "cyclist")}));
  const PairingResult r = pair_frames(pred, "pred.json", two_gt_frames(), "gt.json", {});
  EXPECT_EQ(r.ignored_other_class, 3u);  // two predictions, one GT box
  ASSERT_EQ(r.frames[0].detections.size(), 1u);
  EXPECT_DOUBLE_EQ(r.frames[0].detections[0].x, 5.4);
  // Evaluating pedestrians instead: the vehicles are the ignored ones.
  PairingOptions ped;
  ped.cls = "pedestrian";
  const PairingResult p = pair_frames(pred, "pred.json", two_gt_frames(), "gt.json", ped);
  ASSERT_EQ(p.frames[0].gt.size(), 1u);
  EXPECT_DOUBLE_EQ(p.frames[0].gt[0].x, 9.0);
  EXPECT_TRUE(p.frames[1].gt.empty());
  EXPECT_EQ(p.ignored_other_class, 4u);  // two predictions, two GT vehicles
}

TEST(PairFrames, AMissingScoreIsADataErrorForPredictions) {
  io::DetectionSet pred;
  pred.frames.push_back(frame("s1", 0, {det(1, 1, 0.5), det(2, 2, std::nullopt)}));
  try {
    (void)pair_frames(pred, "pred.json", two_gt_frames(), "gt.json", {});
    FAIL() << "no error";
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), "pred.json");
    EXPECT_EQ(e.field(), "frames[0].boxes[1].score");
  }
}

TEST(PairFrames, ALabelSetWithoutScoresKeepsItsBoxesAndNoScores) {
  io::DetectionSet labels;
  labels.frames.push_back(frame("s0", 3, {det(5.5, -2.25, 0.9)}));
  labels.frames.push_back(frame("s1", 0, {det(-12.0, 7.5, std::nullopt)}));
  PairingOptions o;
  o.scores_optional = true;
  const PairingResult r = pair_frames(labels, "labels.json", two_gt_frames(), "gt.json", o);
  EXPECT_FALSE(r.scored);
  for (const auto& f : r.frames) {
    EXPECT_EQ(f.detections.size(), 1u);
    EXPECT_TRUE(f.scores.empty());  // one box without a score: no frame keeps scores
  }
  // All scored: scores kept.
  labels.frames[1].boxes[0].score = 0.2;
  const PairingResult s = pair_frames(labels, "labels.json", two_gt_frames(), "gt.json", o);
  EXPECT_TRUE(s.scored);
  EXPECT_EQ(s.frames[1].scores, (std::vector<double>{0.2}));
}

TEST(RecordedRange, RoundTripsAndRejectsMalformedRanges) {
  io::DetectionSet gt;
  EXPECT_FALSE(recorded_range(gt, "gt.json").has_value());
  const core::BevRange r{-30.5, 70.25, -12.0, 18.0};
  gt.extra["bev_range"] = range_to_json(r);
  EXPECT_EQ(recorded_range(gt, "gt.json"), r);
  gt.extra["bev_range"]["y_min"] = "low";
  try {
    (void)recorded_range(gt, "gt.json");
    FAIL() << "no error";
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), "gt.json");
    EXPECT_EQ(e.field(), "bev_range.y_min");
  }
  gt.extra["bev_range"] = range_to_json({5.0, 5.0, -1.0, 1.0});
  EXPECT_THROW((void)recorded_range(gt, "gt.json"), DataError);
}

/// Frames held in memory: (seq_a, 4), (seq_a, 5), (seq_b, 0); the learner at x = 10, facing +y.
class Frames final : public core::IndexedDataset {
 public:
  Frames() : core::IndexedDataset("frames") {
    set_info({"frames", "source", core::BevRange{-20.0, 20.0, -20.0, 20.0}});
    add_split("train", {0, 1});
    add_split("test", {2});
  }
  std::size_t size() const override { return 3; }
  core::Frame frame(std::size_t i) const override {
    core::Frame f;
    f.sequence = i < 2 ? "seq_a" : "seq_b";
    f.index = i < 2 ? 4 + static_cast<int>(i) : 0;
    core::AgentFrame learner;
    learner.T_world_from_sensor = core::make_pose(10.0, 0.0, 1.9, 0, 0, std::numbers::pi / 2);
    f.agents.push_back(learner);
    auto object = [&](int id, core::ObjectClass cls, double x, double y, std::uint32_t points) {
      core::Object o;
      o.id = id;
      o.cls = cls;
      o.type = cls == core::ObjectClass::vehicle ? "car" : "pedestrian";
      o.box_world = core::Box3D{x, y, 0.75, 4.4, 1.9, 1.6, 0.2 + 0.1 * id};
      o.points_per_agent = {points};
      return o;
    };
    f.objects.push_back(object(7, core::ObjectClass::vehicle, 13.0, 5.5 + i, 40));
    f.objects.push_back(object(8, core::ObjectClass::vehicle, 4.0, -6.0, 0));  // unseen
    f.objects.push_back(object(9, core::ObjectClass::pedestrian, 11.0, 2.0, 12));
    f.objects.push_back(object(10, core::ObjectClass::vehicle, 10.0, 35.0, 80));  // out of range
    return f;
  }
};

TEST(GroundTruthSet, OneFramePerIndexWithTheRuleRecorded) {
  const Frames ds;
  eval::GroundTruthOptions o;
  o.range = ds.info().bev_range;
  const io::DetectionSet set =
      ground_truth_set(ds, {2, 0}, o, {{"data", "frames"}, {"split", "x"}});
  ASSERT_EQ(set.frames.size(), 2u);
  EXPECT_EQ(set.frames[0].sequence, "seq_b");
  EXPECT_EQ(set.frames[1].index, 4);
  ASSERT_EQ(set.frames[0].boxes.size(), 1u);  // the seen vehicle in range only
  const io::Detection& d = set.frames[0].boxes[0];
  const auto want = eval::learner_ground_truth(ds.frame(2), o);
  ASSERT_EQ(want.size(), 1u);
  EXPECT_EQ(d.box, want[0]);
  EXPECT_FALSE(d.score.has_value());
  EXPECT_EQ(d.cls, "vehicle");
  EXPECT_EQ(d.extra["id"], 7);
  EXPECT_EQ(d.extra["type"], "car");
  EXPECT_EQ(d.extra["learner_points"], 40);
  EXPECT_EQ(set.extra["ground_truth"], (nlohmann::json{{"data", "frames"},
                                                       {"split", "x"},
                                                       {"min_points", 1},
                                                       {"visible_to", "learner"},
                                                       {"vehicles_only", true}}));
  EXPECT_EQ(recorded_range(set, "set"), o.range);
}

TEST(LearnerEvalFrames, PredictionsOnDatasetFramesAgainstTheLearnersGroundTruth) {
  const Frames ds;
  eval::GroundTruthOptions gt;
  gt.range = ds.info().bev_range;
  io::DetectionSet pred;
  pred.frames.push_back(
      frame("seq_a", 5, {det(3.0, -1.0, 0.75), det(30.0, 0.0, std::nullopt, "cyclist")}));
  pred.frames.push_back(frame("seq_z", 1, {det(1.0, 1.0, 0.5)}));  // not among the indices: unused
  const LearnerEvalFrames r = learner_eval_frames(pred, ds, {1, 2, 0}, gt);
  ASSERT_EQ(r.frames.size(), 3u);
  EXPECT_EQ(r.sequences, (std::vector<std::string>{"seq_a", "seq_b", "seq_a"}));
  for (std::size_t k = 0; k < 3; ++k) {
    const std::size_t i = std::vector<std::size_t>{1, 2, 0}[k];
    EXPECT_EQ(r.frames[k].gt, eval::learner_ground_truth(ds.frame(i), gt)) << k;
  }
  // Every predicted box as it is (any class, any centre); no score ranks as 1.
  ASSERT_EQ(r.frames[0].detections.size(), 2u);
  EXPECT_DOUBLE_EQ(r.frames[0].detections[1].x, 30.0);
  EXPECT_EQ(r.frames[0].scores, (std::vector<double>{0.75, 1.0}));
  EXPECT_TRUE(r.frames[1].detections.empty());
  EXPECT_TRUE(r.frames[2].scores.empty());
}

}  // namespace
}  // namespace lde::data
