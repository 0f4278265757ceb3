// DAIR-V2X-C reader on the hand-made fixture tests/fixtures/io/dair (written by its make_fixture.py
// from the devkit's documented layout; the values checked here are the ones chosen there).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <numbers>

#include "lde/core/error.hpp"
#include "lde/io/dair.hpp"
#include "test_dataset_util.hpp"

namespace fs = std::filesystem;
using lde::core::ObjectClass;

namespace {

const fs::path kRoot = fs::path(LDE_TEST_DATA_DIR) / "io" / "dair";
constexpr double kPi = std::numbers::pi;

Eigen::Isometry3d pose(double x, double y, double z, double yaw) { return lde::core::make_pose(x, y, z, 0, 0, yaw); }

bool near(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double tol = 1e-9) {
  return (a.matrix() - b.matrix()).cwiseAbs().maxCoeff() < tol;
}

}  // namespace

TEST(Dair, DetectsTheRoot) {
  EXPECT_TRUE(lde::io::is_dair_root(kRoot));
  EXPECT_FALSE(lde::io::is_dair_root(kRoot / "cooperative"));
  EXPECT_THROW(lde::io::DairDataset(kRoot / "cooperative"), lde::UsageError);
}

TEST(Dair, FramesInBatchOrderWithSplits) {
  lde::io::DairDataset ds(kRoot);
  ASSERT_EQ(ds.size(), 3u);
  EXPECT_EQ(ds.info().domain, "dair");
  EXPECT_DOUBLE_EQ(ds.info().bev_range.x_min, -100.8);
  EXPECT_DOUBLE_EQ(ds.info().bev_range.y_max, 40.0);
  // Batches "3" then "7"; two sequences → train / test (split_of_sequences).
  EXPECT_EQ(ds.split("train"), (std::vector<std::size_t>{0}));
  EXPECT_EQ(ds.split("test"), (std::vector<std::size_t>{1, 2}));
  EXPECT_TRUE(ds.split("val").empty());
  lde::io::DairOptions opts;
  opts.split_file = kRoot / "split.json";
  lde::io::DairDataset with_file(kRoot, opts);
  EXPECT_EQ(with_file.split("train"), (std::vector<std::size_t>{0, 1}));
  EXPECT_EQ(with_file.split("val"), (std::vector<std::size_t>{2}));
  EXPECT_TRUE(with_file.split("test").empty());
}

TEST(Dair, CooperativeFrame) {
  lde::io::DairDataset ds(kRoot);
  const auto f = ds.frame(1);
  EXPECT_EQ(f.sequence, "7");
  EXPECT_EQ(f.index, 10);
  EXPECT_NEAR(f.timestamp_s, 1626155124.88, 1e-6);
  ASSERT_EQ(f.agents.size(), 2u);
  EXPECT_EQ(f.agents[0].id, 0);
  EXPECT_EQ(f.agents[0].kind, lde::core::AgentKind::vehicle);
  EXPECT_EQ(f.agents[1].id, 1);
  EXPECT_EQ(f.agents[1].kind, lde::core::AgentKind::infrastructure);
  EXPECT_EQ(f.agents[1].lidar, lde::io::dair_infrastructure_lidar());
  // novatel_to_world (Rz 30°, t) · lidar_to_novatel (Rz 90°, (0.5, 0, 1.5)).
  EXPECT_TRUE(near(f.agents[0].T_world_from_sensor,
                   pose(1000.0 + 0.5 * std::cos(kPi / 6), 2000.0 + 0.5 * std::sin(kPi / 6), 11.5, 2 * kPi / 3)));
  // virtuallidar_to_world + the entry's system_error_offset (0.5, −0.25), not relative_error.
  EXPECT_TRUE(near(f.agents[1].T_world_from_sensor, pose(1030.5, 1989.75, 16.0, -kPi / 2)));
  // Intensity as stored.
  ASSERT_EQ(f.agents[0].cloud.size(), 3u);
  EXPECT_FLOAT_EQ(f.agents[0].cloud.intensity(0), 37.0f);
  // Objects from world_8_points: Car and Truck; the traffic cone is skipped.
  ASSERT_EQ(f.objects.size(), 2u);
  const auto& car = f.objects[0];
  EXPECT_EQ(car.cls, ObjectClass::vehicle);
  EXPECT_EQ(car.type, "car");
  EXPECT_NEAR(car.box_world.x, 1012.0, 1e-9);
  EXPECT_NEAR(car.box_world.y, 2004.0, 1e-9);
  EXPECT_NEAR(car.box_world.z, 10.8, 1e-9);
  EXPECT_NEAR(car.box_world.l, 4.5, 1e-9);
  EXPECT_NEAR(car.box_world.w, 1.9, 1e-9);
  EXPECT_NEAR(car.box_world.h, 1.6, 1e-9);
  EXPECT_NEAR(car.box_world.yaw, 0.6, 1e-9);
  const auto& truck = f.objects[1];
  EXPECT_EQ(truck.type, "truck");
  EXPECT_NEAR(truck.box_world.l, 9.0, 1e-9);
  EXPECT_NEAR(truck.box_world.yaw, -2.0, 1e-9);
  // Points per agent counted in the clouds (two vehicle points on the car, one RSU point each).
  EXPECT_EQ(car.points_per_agent, (std::vector<std::uint32_t>{2, 1}));
  EXPECT_EQ(truck.points_per_agent, (std::vector<std::uint32_t>{0, 1}));
}

TEST(Dair, OffsetFallsBackToRelativeError) {
  lde::io::DairDataset ds(kRoot);
  const auto f = ds.frame(2);  // entry without system_error_offset: the calib's (9, 9)
  EXPECT_EQ(f.index, 11);
  EXPECT_TRUE(near(f.agents[1].T_world_from_sensor, pose(1039.0, 1999.0, 16.0, -kPi / 2)));
  ASSERT_EQ(f.objects.size(), 1u);
  EXPECT_EQ(f.objects[0].points_per_agent, (std::vector<std::uint32_t>{2, 0}));  // RSU cloud now misses it
}

TEST(Dair, IntensityScale) {
  lde::io::DairOptions opts;
  opts.intensity_scale = 1.0 / 255.0;
  lde::io::DairDataset ds(kRoot, opts);
  const auto f = ds.frame(1);
  EXPECT_FLOAT_EQ(f.agents[0].cloud.intensity(1), 1.0f);
}

TEST(Dair, SingleSideLabels) {
  lde::io::DairOptions vopts;
  vopts.labels = lde::io::DairLabelSource::vehicle;
  lde::io::DairDataset veh(kRoot, vopts);
  const auto f = veh.frame(1);
  ASSERT_EQ(f.objects.size(), 2u);
  EXPECT_EQ(f.objects[0].cls, ObjectClass::pedestrian);
  const Eigen::Vector3d c = f.agents[0].T_world_from_sensor * Eigen::Vector3d(8.0, -2.0, -0.9);
  EXPECT_NEAR(f.objects[0].box_world.x, c.x(), 1e-9);
  EXPECT_NEAR(f.objects[0].box_world.y, c.y(), 1e-9);
  EXPECT_NEAR(f.objects[0].box_world.z, c.z(), 1e-9);
  EXPECT_DOUBLE_EQ(f.objects[0].box_world.l, 0.5);
  EXPECT_DOUBLE_EQ(f.objects[0].box_world.w, 0.6);
  EXPECT_DOUBLE_EQ(f.objects[0].box_world.h, 1.7);
  EXPECT_NEAR(f.objects[0].box_world.yaw, 0.25 + 2 * kPi / 3, 1e-9);
  EXPECT_EQ(f.objects[1].type, "van");  // numbers written as strings are accepted
  EXPECT_EQ(f.objects[1].cls, ObjectClass::vehicle);
  EXPECT_DOUBLE_EQ(f.objects[1].box_world.l, 5.1);

  lde::io::DairOptions iopts;
  iopts.labels = lde::io::DairLabelSource::infrastructure;
  lde::io::DairDataset inf(kRoot, iopts);
  const auto g = inf.frame(1);
  ASSERT_EQ(g.objects.size(), 1u);
  EXPECT_EQ(g.objects[0].cls, ObjectClass::cyclist);
  EXPECT_EQ(g.objects[0].type, "motorcyclist");
  EXPECT_NEAR(g.objects[0].box_world.yaw, lde::core::normalize_angle(3.0 - kPi / 2), 1e-9);
  const Eigen::Vector3d d = g.agents[1].T_world_from_sensor * Eigen::Vector3d(20.0, 4.0, -5.2);
  EXPECT_NEAR(g.objects[0].box_world.x, d.x(), 1e-9);
}

TEST(DairMalformed, ErrorsNameTheFileAndKey) {
  const fs::path tmp = lde::test::temp_dir("dair_bad");
  fs::copy(kRoot, tmp, fs::copy_options::recursive);
  const fs::path coop = tmp / "cooperative" / "data_info.json";
  const std::string coop_good = lde::test::read_text(coop);
  auto edit = [](const fs::path& p, const std::string& from, const std::string& to) {
    std::string s = lde::test::read_text(p);
    ASSERT_NE(s.find(from), std::string::npos) << from;
    s.replace(s.find(from), from.size(), to);
    lde::test::write_text(p, s);
  };
  // Index problems surface when opening.
  edit(coop, "\"vehicle_pointcloud_path\"", "\"vehicle_pcd\"");
  lde::test::expect_data_error([&] { lde::io::DairDataset{tmp}; }, "data_info.json", "[0].vehicle_pointcloud_path");
  lde::test::write_text(coop, coop_good);
  edit(coop, "vehicle-side/velodyne/000010.pcd", "vehicle-side/velodyne/999999.pcd");
  lde::test::expect_data_error([&] { lde::io::DairDataset{tmp}; }, "data_info.json", "[0].vehicle_pointcloud_path");
  lde::test::write_text(coop, coop_good);
  edit(coop, "[", "{");
  EXPECT_THROW(lde::io::DairDataset{tmp}, lde::DataError);
  lde::test::write_text(coop, coop_good);

  // File problems surface when a frame is read.
  lde::io::DairDataset ds(tmp);
  const fs::path calib = tmp / "vehicle-side" / "calib" / "lidar_to_novatel" / "000010.json";
  const std::string calib_good = lde::test::read_text(calib);
  lde::test::write_text(calib, R"({"transform": {"rotation": [[1, 0, 0], [0, 2, 0], [0, 0, 1]], "translation": [0, 0, 0]}})");
  lde::test::expect_data_error([&] { ds.frame(1); }, "lidar_to_novatel/000010.json", "transform.rotation");
  lde::test::write_text(calib, R"({"transform": {"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}})");
  lde::test::expect_data_error([&] { ds.frame(1); }, "lidar_to_novatel/000010.json", "transform.translation");
  lde::test::write_text(calib, calib_good);

  const fs::path label = tmp / "cooperative" / "label_world" / "000010.json";
  const std::string label_good = lde::test::read_text(label);
  edit(label, "\"Car\"", "\"Spaceship\"");
  lde::test::expect_data_error([&] { ds.frame(1); }, "label_world/000010.json", "[0].type");
  lde::test::write_text(label, label_good);
  // Corners out of the documented order: swap the first two.
  {
    nlohmann::json j = nlohmann::json::parse(label_good);
    std::swap(j[0]["world_8_points"][0], j[0]["world_8_points"][2]);
    lde::test::write_text(label, j.dump());
    lde::test::expect_data_error([&] { ds.frame(1); }, "label_world/000010.json", "[0].world_8_points");
    j = nlohmann::json::parse(label_good);
    j[0]["world_8_points"].erase(7);
    lde::test::write_text(label, j.dump());
    lde::test::expect_data_error([&] { ds.frame(1); }, "label_world/000010.json", "[0].world_8_points");
  }
  lde::test::write_text(label, label_good);
  EXPECT_NO_THROW(ds.frame(1));

  // A file that an index entry names but that is missing: the entry and key are named.
  {
    const fs::path veh = tmp / "vehicle-side" / "data_info.json";
    const std::string veh_good = lde::test::read_text(veh);
    edit(veh, "calib/novatel_to_world/000010.json", "calib/novatel_to_world/missing.json");
    lde::io::DairDataset ds2(tmp);
    lde::test::expect_data_error([&] { ds2.frame(1); }, "vehicle-side/data_info.json[0]", "calib_novatel_to_world_path");
    lde::test::write_text(veh, veh_good);
    edit(coop, "cooperative/label_world/000010.json", "cooperative/label_world");  // a directory
    lde::io::DairDataset ds3(tmp);
    lde::test::expect_data_error([&] { ds3.frame(1); }, "cooperative/data_info.json[0]", "cooperative_label_path");
    lde::test::write_text(coop, coop_good);
  }
  // Finite corners whose box is not (|x| near 1e308 overflows the edge lengths).
  {
    nlohmann::json j = nlohmann::json::parse(label_good);
    j[0]["world_8_points"][4][0] = -1e308;
    lde::test::write_text(label, j.dump());
    lde::test::expect_data_error([&] { ds.frame(1); }, "label_world/000010.json", "[0].world_8_points");
    lde::test::write_text(label, label_good);
  }

  // No system_error_offset and no relative_error.
  const fs::path inf = tmp / "infrastructure-side" / "calib" / "virtuallidar_to_world" / "001011.json";
  edit(inf, "\"relative_error\"", "\"other\"");
  lde::test::expect_data_error([&] { ds.frame(2); }, "data_info.json[1]", "system_error_offset");
  fs::remove_all(tmp);
}
