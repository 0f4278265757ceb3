// V2X-Sim 2.0 reader on the hand-made fixture tests/fixtures/io/v2xsim (written by its make_fixture.py
// from the nuScenes schema; the values checked here are the ones chosen there).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <numbers>

#include "lde/core/error.hpp"
#include "lde/io/v2xsim.hpp"
#include "test_dataset_util.hpp"

namespace fs = std::filesystem;
using lde::core::AgentKind;
using lde::core::ObjectClass;

namespace {

const fs::path kRoot = fs::path(LDE_TEST_DATA_DIR) / "io" / "v2xsim";
constexpr double kDeg = std::numbers::pi / 180.0;

bool near(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double tol = 1e-9) {
  return (a.matrix() - b.matrix()).cwiseAbs().maxCoeff() < tol;
}

}  // namespace

TEST(V2xSim, DetectsTheRoot) {
  EXPECT_TRUE(lde::io::is_v2xsim_root(kRoot));
  EXPECT_FALSE(lde::io::is_v2xsim_root(kRoot / "sweeps"));
  EXPECT_THROW(lde::io::V2xSimDataset(kRoot / "sweeps"), lde::UsageError);
  lde::io::V2xSimOptions o;
  o.version = "v2.0";
  EXPECT_THROW(lde::io::V2xSimDataset(kRoot, o), lde::UsageError);
}

TEST(V2xSim, ScenesSamplesAndSplits) {
  lde::io::V2xSimDataset ds(kRoot);
  ASSERT_EQ(ds.size(), 3u);
  EXPECT_EQ(ds.info().domain, "v2xsim");
  EXPECT_EQ(ds.split("train"), (std::vector<std::size_t>{0, 1}));
  EXPECT_EQ(ds.split("test"), (std::vector<std::size_t>{2}));
  EXPECT_TRUE(ds.split("val").empty());
  const auto f2 = ds.frame(2);
  EXPECT_EQ(f2.sequence, "scene_2");
  EXPECT_EQ(f2.index, 0);
  EXPECT_DOUBLE_EQ(f2.timestamp_s, 5.0);
  EXPECT_TRUE(f2.objects.empty());
}

TEST(V2xSim, FrameAgentsPosesAndClouds) {
  lde::io::V2xSimDataset ds(kRoot);
  const auto f = ds.frame(0);
  EXPECT_EQ(f.sequence, "scene_1");
  EXPECT_EQ(f.index, 0);
  EXPECT_DOUBLE_EQ(f.timestamp_s, 1.0);
  ASSERT_EQ(f.agents.size(), 3u);
  EXPECT_EQ(f.agents[0].id, 1);  // smallest vehicle is the learner
  EXPECT_EQ(f.agents[1].id, 2);
  EXPECT_EQ(f.agents[2].id, 0);  // the RSU, last
  EXPECT_EQ(f.agents[0].kind, AgentKind::vehicle);
  EXPECT_EQ(f.agents[2].kind, AgentKind::infrastructure);
  using lde::core::make_pose;
  EXPECT_TRUE(near(f.agents[0].T_world_from_sensor,
                   make_pose(100, 50, 0, 0, 0, 30 * kDeg) * make_pose(0.5, 0, 1.7, 0, 0, 90 * kDeg)));
  EXPECT_TRUE(near(f.agents[2].T_world_from_sensor, make_pose(115, 40, 0, 0, 0, 0) * make_pose(0, 0, 5, 0, 10 * kDeg, 0)));
  EXPECT_DOUBLE_EQ(f.agents[0].lidar.mount_height_m, 1.7);
  EXPECT_DOUBLE_EQ(f.agents[2].lidar.mount_height_m, 5.0);
  EXPECT_EQ(f.agents[0].lidar.beams(), 32);
  // Clouds: x, y, z, intensity kept, ring dropped; the RSU's NaN point dropped.
  ASSERT_EQ(f.agents[0].cloud.size(), 3u);
  EXPECT_FLOAT_EQ(f.agents[0].cloud.intensity(1), 0.25f);
  const Eigen::Vector3d w = f.agents[0].T_world_from_sensor * f.agents[0].cloud.point(0).cast<double>();
  EXPECT_NEAR(w.x(), 110.0, 1e-4);
  EXPECT_NEAR(w.y(), 52.0, 1e-4);
  EXPECT_NEAR(w.z(), 0.8, 1e-4);
  EXPECT_EQ(f.agents[2].cloud.size(), 1u);
}

TEST(V2xSim, ObjectsClassesBodiesAndPoints) {
  lde::io::V2xSimDataset ds(kRoot);
  const auto f = ds.frame(0);
  // car A, pedestrian, bicycle, agent 2's body (truck); barrier skipped, duplicate row merged,
  // the learner's own body (inst_body1) is its box_world, not an object.
  ASSERT_EQ(f.objects.size(), 4u);
  EXPECT_EQ(f.objects[0].id, 0);
  EXPECT_EQ(f.objects[1].id, 1);
  EXPECT_EQ(f.objects[2].id, 2);
  EXPECT_EQ(f.objects[3].id, 5);
  const auto& car = f.objects[0];
  EXPECT_EQ(car.cls, ObjectClass::vehicle);
  EXPECT_EQ(car.type, "car");
  EXPECT_DOUBLE_EQ(car.box_world.x, 110.0);
  EXPECT_DOUBLE_EQ(car.box_world.l, 4.5);  // size is [w, l, h]
  EXPECT_DOUBLE_EQ(car.box_world.w, 1.9);
  EXPECT_DOUBLE_EQ(car.box_world.h, 1.6);
  EXPECT_NEAR(car.box_world.yaw, 0.4, 1e-12);
  EXPECT_EQ(f.objects[1].cls, ObjectClass::pedestrian);
  EXPECT_EQ(f.objects[2].cls, ObjectClass::cyclist);
  EXPECT_EQ(f.objects[2].type, "bicycle");
  EXPECT_EQ(f.objects[3].type, "truck");
  ASSERT_TRUE(f.agents[0].box_world.has_value());
  EXPECT_DOUBLE_EQ(f.agents[0].box_world->l, 4.4);
  ASSERT_TRUE(f.agents[1].box_world.has_value());
  EXPECT_DOUBLE_EQ(f.agents[1].box_world->l, 7.0);
  EXPECT_FALSE(f.agents[2].box_world.has_value());
  EXPECT_EQ(car.points_per_agent, (std::vector<std::uint32_t>{2, 1, 0}));
  EXPECT_EQ(f.objects[1].points_per_agent, (std::vector<std::uint32_t>{0, 1, 1}));

  const auto g = ds.frame(1);
  ASSERT_EQ(g.agents.size(), 2u);
  EXPECT_TRUE(g.agents[1].cloud.empty());
  ASSERT_EQ(g.objects.size(), 1u);
  EXPECT_FALSE(g.agents[0].box_world.has_value());
  EXPECT_EQ(g.objects[0].points_per_agent, (std::vector<std::uint32_t>{1, 0}));
}

TEST(V2xSimMalformed, ErrorsNameTheFileAndKey) {
  const fs::path tmp = lde::test::temp_dir("v2xsim_bad");
  fs::copy(kRoot, tmp, fs::copy_options::recursive);
  const fs::path tables = tmp / "v2.0-mini";
  auto patch = [&](const std::string& table, auto&& change) {
    const fs::path p = tables / (table + ".json");
    const std::string good = lde::test::read_text(p);
    nlohmann::json j = nlohmann::json::parse(good);
    change(j);
    lde::test::write_text(p, j.dump());
    return good;
  };
  std::string good = patch("sample_data", [](nlohmann::json& j) { j[1]["calibrated_sensor_token"] = "nope"; });
  lde::test::expect_data_error([&] { lde::io::V2xSimDataset{tmp}; }, "sample_data.json", "[1].calibrated_sensor_token");
  lde::test::write_text(tables / "sample_data.json", good);
  good = patch("ego_pose", [](nlohmann::json& j) { j[0]["rotation"] = {1.0, 1.0, 0.0, 0.0}; });
  lde::test::expect_data_error([&] { lde::io::V2xSimDataset{tmp}; }, "ego_pose.json", "[0].rotation");
  lde::test::write_text(tables / "ego_pose.json", good);
  good = patch("category", [](nlohmann::json& j) { j[0]["name"] = "spaceship"; });
  lde::test::expect_data_error([&] { lde::io::V2xSimDataset{tmp}; }, "category.json", "[0].name");
  lde::test::write_text(tables / "category.json", good);
  good = patch("sample_annotation", [](nlohmann::json& j) { j[0].erase("size"); });
  lde::test::expect_data_error([&] { lde::io::V2xSimDataset{tmp}; }, "sample_annotation.json", "[0].size");
  lde::test::write_text(tables / "sample_annotation.json", good);
  good = patch("sample", [](nlohmann::json& j) { j[1]["next"] = "s1_0"; });
  lde::test::expect_data_error([&] { lde::io::V2xSimDataset{tmp}; }, "sample.json", "[1].next");
  lde::test::write_text(tables / "sample.json", good);
  fs::remove(tables / "instance.json");
  EXPECT_THROW(lde::io::V2xSimDataset{tmp}, lde::IoError);
  fs::copy(kRoot / "v2.0-mini" / "instance.json", tables / "instance.json");

  lde::io::V2xSimDataset ds(tmp);
  const fs::path bin = tmp / "sweeps" / "LIDAR_TOP_id_1" / "scene_1_000000.pcd.bin";
  const std::string pts = lde::test::read_text(bin);
  lde::test::write_text(bin, pts.substr(0, pts.size() - 6));  // truncated mid-point
  lde::test::expect_data_error([&] { ds.frame(0); }, "scene_1_000000.pcd.bin", "size");
  lde::test::write_text(bin, pts);
  // A sweep that sample_data.json names but that is missing: the row and key are named.
  fs::remove(bin);
  lde::test::expect_data_error([&] { ds.frame(0); }, "sample_data.json", "[1].filename");
  fs::remove_all(tmp);
}
