#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "lde/core/error.hpp"
#include "lde/eval/ground_truth.hpp"

namespace lde::eval {
namespace {

using core::Box3D;
using core::Frame;
using core::Object;
using core::ObjectClass;

constexpr double kYaw = 0.5236;  // learner heading, rad (not a "nice" angle on purpose)

// A world box placed at (dx, dy) metres in the learner's sensor frame with yaw `rel_yaw` there.
Box3D world_box_at(const Eigen::Isometry3d& T_world_from_sensor, double dx, double dy,
                   double rel_yaw) {
  const Eigen::Vector3d c = T_world_from_sensor * Eigen::Vector3d(dx, dy, -1.0);
  return {c.x(), c.y(), c.z(), 4.5, 1.9, 1.6, rel_yaw + kYaw};
}

Object make_object(int id, ObjectClass cls, Box3D box, std::vector<std::uint32_t> pts) {
  Object o;
  o.id = id;
  o.cls = cls;
  o.type = cls == ObjectClass::vehicle ? "car" : "pedestrian";
  o.box_world = box;
  o.points_per_agent = std::move(pts);
  return o;
}

// Learner at (10, 5, 1.9) heading kYaw, one CAV; objects placed in the learner frame.
Frame make_frame() {
  Frame f;
  f.sequence = "seq7";
  f.index = 3;
  core::AgentFrame learner, cav;
  learner.id = 0;
  learner.T_world_from_sensor = core::make_pose(10, 5, 1.9, 0, 0, kYaw);
  cav.id = 4;
  cav.T_world_from_sensor = core::make_pose(40, -3, 1.9, 0, 0, 2.0);
  f.agents = {learner, cav};
  const auto& T = f.agents[0].T_world_from_sensor;
  f.objects = {
      make_object(1, ObjectClass::vehicle, world_box_at(T, 12.0, -3.0, 0.3), {5, 0}),  // seen
      make_object(2, ObjectClass::vehicle, world_box_at(T, 20.0, 8.0, -1.0), {0, 9}),  // CAV only
      make_object(3, ObjectClass::pedestrian, world_box_at(T, 5.0, 1.0, 0.0), {30, 30}),  // class
      make_object(4, ObjectClass::vehicle, world_box_at(T, 60.0, 0.0, 0.0), {50, 50}),    // out
      make_object(5, ObjectClass::vehicle, world_box_at(T, -30.0, 2.0, 0.0), {1, 2}),     // 1 pt
      make_object(6, ObjectClass::vehicle, world_box_at(T, 8.0, 8.0, 0.0), {0, 0}),       // unseen
  };
  return f;
}

std::vector<int> ids(const std::vector<GroundTruthObject>& gt) {
  std::vector<int> out;
  for (const auto& g : gt) out.push_back(g.object_id);
  return out;
}

TEST(GroundTruth, LearnerRuleKeepsObjectsWithPointsInLearnerScan) {
  GroundTruthOptions opt;
  const auto gt = learner_ground_truth_objects(make_frame(), opt);
  EXPECT_EQ(ids(gt), (std::vector<int>{1, 5}));
  opt.min_points = 2;
  EXPECT_EQ(ids(learner_ground_truth_objects(make_frame(), opt)), (std::vector<int>{1}));
  opt.min_points = 6;
  EXPECT_TRUE(learner_ground_truth_objects(make_frame(), opt).empty());
}

TEST(GroundTruth, BoxesAreInTheLearnerSensorFrame) {
  const auto boxes = learner_ground_truth(make_frame(), {});
  ASSERT_EQ(boxes.size(), 2u);
  EXPECT_NEAR(boxes[0].x, 12.0, 1e-9);
  EXPECT_NEAR(boxes[0].y, -3.0, 1e-9);
  EXPECT_NEAR(boxes[0].z, -1.0, 1e-9);
  EXPECT_NEAR(boxes[0].yaw, 0.3, 1e-9);
  EXPECT_DOUBLE_EQ(boxes[0].l, 4.5);
  EXPECT_DOUBLE_EQ(boxes[0].w, 1.9);
  EXPECT_NEAR(boxes[1].x, -30.0, 1e-9);
  EXPECT_NEAR(boxes[1].y, 2.0, 1e-9);
}

TEST(GroundTruth, AnyRuleUsesEveryAgentsScan) {
  GroundTruthOptions opt;
  opt.visible_to = GroundTruthOptions::VisibleTo::any;
  const auto gt = learner_ground_truth_objects(make_frame(), opt);
  EXPECT_EQ(ids(gt), (std::vector<int>{1, 2, 5}));
  EXPECT_EQ(gt[1].learner_points, 0u);
  EXPECT_EQ(gt[1].max_points, 9u);
  // ≥ k in ONE agent's scan, not the sum over agents: object 5 has 1 + 2 points.
  opt.min_points = 3;
  EXPECT_EQ(ids(learner_ground_truth_objects(make_frame(), opt)), (std::vector<int>{1, 2}));
}

TEST(GroundTruth, MinPointsZeroKeepsEveryObjectInRange) {
  GroundTruthOptions opt;
  opt.min_points = 0;
  EXPECT_EQ(ids(learner_ground_truth_objects(make_frame(), opt)), (std::vector<int>{1, 2, 5, 6}));
  opt.vehicles_only = false;
  EXPECT_EQ(ids(learner_ground_truth_objects(make_frame(), opt)),
            (std::vector<int>{1, 2, 3, 5, 6}));
}

TEST(GroundTruth, RangeIsHalfOpenOnTheCentre) {
  // An exact boundary needs exact coordinates: identity learner pose here.
  Frame f = make_frame();
  f.agents[0].T_world_from_sensor = Eigen::Isometry3d::Identity();
  f.objects = {make_object(10, ObjectClass::vehicle, {40.0, 0, 0, 4, 2, 1.5, 0}, {3, 0}),
               make_object(11, ObjectClass::vehicle, {-40.0, 0, 0, 4, 2, 1.5, 0}, {3, 0}),
               make_object(12, ObjectClass::vehicle, {0, 39.9, 0, 4, 2, 1.5, 0}, {3, 0}),
               make_object(13, ObjectClass::vehicle, {0, 40.0, 0, 4, 2, 1.5, 0}, {3, 0})};
  GroundTruthOptions opt;
  opt.range = {-40.0, 40.0, -40.0, 40.0};
  // x_min / y_min inclusive, x_max / y_max exclusive; a box overhanging the edge still counts.
  EXPECT_EQ(ids(learner_ground_truth_objects(f, opt)), (std::vector<int>{11, 12}));
}

TEST(GroundTruth, NoCountsRecordedMeansUnseen) {
  Frame f = make_frame();
  for (auto& o : f.objects) o.points_per_agent.clear();
  EXPECT_TRUE(learner_ground_truth(f, {}).empty());
  GroundTruthOptions all;
  all.min_points = 0;
  EXPECT_EQ(learner_ground_truth(f, all).size(), 4u);
}

TEST(GroundTruth, BadInputRaises) {
  Frame f = make_frame();
  f.objects[2].points_per_agent = {1, 2, 3};
  try {
    (void)learner_ground_truth(f, {});
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), "seq7/3");
    EXPECT_EQ(e.field(), "objects[2].points_per_agent");
  }
  Frame empty;
  EXPECT_THROW((void)learner_ground_truth(empty, {}), DataError);
  GroundTruthOptions bad;
  bad.min_points = -1;
  EXPECT_THROW((void)learner_ground_truth(make_frame(), bad), ConfigError);
  bad = {};
  bad.range = {10, 10, -1, 1};
  EXPECT_THROW((void)learner_ground_truth(make_frame(), bad), ConfigError);
  bad.range = {std::nan(""), 10, -1, 1};
  EXPECT_THROW((void)learner_ground_truth(make_frame(), bad), ConfigError);
}

TEST(GroundTruth, VisibleToNames) {
  EXPECT_EQ(visible_to_from_string("any"), GroundTruthOptions::VisibleTo::any);
  EXPECT_EQ(to_string(visible_to_from_string("learner")), "learner");
  EXPECT_THROW(visible_to_from_string("all"), UsageError);
}

}  // namespace
}  // namespace lde::eval
