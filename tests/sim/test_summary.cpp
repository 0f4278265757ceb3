// lde info's statistics on a hand-made dataset with known answers.
#include <gtest/gtest.h>

#include "lde/core/error.hpp"
#include "lde/sim/summary.hpp"

namespace lde::sim {
namespace {

core::Object vehicle(int id, const std::string& type, double x, double y, double l,
                     std::vector<std::uint32_t> pts) {
  core::Object o;
  o.id = id;
  o.type = type;
  o.box_world = {x, y, 0.8, l, 1.9, 1.6, 0.0};
  o.points_per_agent = std::move(pts);
  return o;
}

class TwoFrames final : public core::Dataset {
 public:
  core::DatasetInfo info() const override { return {"mem", "test", {-50, 50, -20, 20}}; }
  std::size_t size() const override { return 3; }
  core::Frame frame(std::size_t i) const override {
    core::Frame f;
    f.sequence = i < 2 ? "a" : "b";
    f.index = static_cast<int>(i);
    core::AgentFrame learner;
    // The learner at world (100, 0) looking along +y: world (100, 30) is 30 m ahead (x = 30).
    learner.T_world_from_sensor = core::make_pose(100, 0, 1.9, 0, 0, M_PI / 2);
    for (int k = 0; k < 10 + static_cast<int>(i); ++k) learner.cloud.push_back(1, 2, 3, 0.1f);
    f.agents.push_back(learner);
    if (i != 1) {
      core::AgentFrame rsu;
      rsu.kind = core::AgentKind::infrastructure;
      for (int k = 0; k < 100; ++k) rsu.cloud.push_back(1, 2, 3, 0.1f);
      f.agents.push_back(rsu);
    }
    const bool two = f.agents.size() == 2;
    auto pts = [&](std::uint32_t a, std::uint32_t b) {
      return two ? std::vector<std::uint32_t>{a, b} : std::vector<std::uint32_t>{a};
    };
    f.objects.push_back(vehicle(1, "car", 100, 30, 4.0, pts(5, 9)));   // in range, seen by both
    f.objects.push_back(vehicle(2, "truck", 90, 10, 8.0, pts(0, 3)));  // in range, only the RSU
    f.objects.push_back(vehicle(3, "car", 100, 45, 5.0, pts(0, 0)));   // in range (x 45), unseen
    f.objects.push_back(vehicle(4, "car", 130, 30, 4.5, pts(2, 2)));   // y = −30: out of range
    core::Object ped;
    ped.id = 9;
    ped.cls = core::ObjectClass::pedestrian;
    ped.box_world = {100, 5, 0.9, 0.5, 0.6, 1.7, 0};
    ped.points_per_agent = pts(4, 4);
    f.objects.push_back(ped);
    return f;
  }
  std::vector<std::string> split_names() const override { return {"train", "test"}; }

 protected:
  std::vector<std::size_t> split_indices(const std::string& name) const override {
    if (name == "train") return {0, 1};
    if (name == "test") return {2};
    throw UsageError("no split " + name);
  }
};

SummaryOptions quiet() {
  SummaryOptions o;
  o.progress.mode = ProgressOptions::Mode::silent;
  return o;
}

TEST(Summary, CountsVisibilityInTheLearnersRange) {
  const TwoFrames ds;
  const SplitSummary s = summarize_split(ds, "train", quiet());
  EXPECT_EQ(s.frames, 2u);
  EXPECT_EQ(s.sequences, 1u);
  EXPECT_DOUBLE_EQ(s.agents_per_frame, 1.5);
  EXPECT_DOUBLE_EQ(s.learner_points, 10.5);
  EXPECT_DOUBLE_EQ(s.other_points, 100.0);
  EXPECT_DOUBLE_EQ(s.points_by_kind.at("infrastructure"), 100.0);
  EXPECT_DOUBLE_EQ(s.vehicles_per_frame, 4.0);
  EXPECT_DOUBLE_EQ(s.pedestrians_per_frame, 1.0);
  EXPECT_DOUBLE_EQ(s.in_range, 3.0);
  EXPECT_DOUBLE_EQ(s.seen_by_learner, 1.0);
  // Frame 0: car 1 and truck 2 seen by some agent; frame 1 (no RSU): car 1 only.
  EXPECT_DOUBLE_EQ(s.seen_by_any, 1.5);
  EXPECT_DOUBLE_EQ(s.learner_over_any, 2.0 / 3.0);
  // Sizes over distinct (sequence, id): cars 1, 3, 4 and truck 2.
  EXPECT_EQ(s.sizes.at("vehicle").count, 4u);
  EXPECT_DOUBLE_EQ(s.sizes.at("car").mean_l, (4.0 + 5.0 + 4.5) / 3);
  EXPECT_DOUBLE_EQ(s.sizes.at("truck").mean_l, 8.0);
  EXPECT_NEAR(s.sizes.at("car").sd_l, std::sqrt(((0.5 * 0.5) + 0.25 + 0) / 3), 1e-12);
}

TEST(Summary, MinPointsAndFrameLimit) {
  const TwoFrames ds;
  SummaryOptions o = quiet();
  o.min_points = 4;  // car 1 (5, 9) still seen by both; truck 2 (0, 3) by none
  const SplitSummary s = summarize_split(ds, "train", o);
  EXPECT_DOUBLE_EQ(s.seen_by_learner, 1.0);
  EXPECT_DOUBLE_EQ(s.seen_by_any, 1.0);
  o = quiet();
  o.max_frames = 1;
  EXPECT_EQ(summarize_split(ds, "train", o).frames, 1u);
  EXPECT_EQ(summarize_split(ds, "test", quiet()).sequences, 1u);
  EXPECT_THROW((void)summarize_split(ds, "val", quiet()), UsageError);
}

}  // namespace
}  // namespace lde::sim
