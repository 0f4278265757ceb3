// OPV2V / V2XSet reader (hand-written fixture tests/fixtures/io/opv2v, see its README) and the OPV2V
// exporter (round trip of hand-built frames).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>

#include "lde/core/error.hpp"
#include "lde/io/opv2v.hpp"
#include "lde/io/pcd.hpp"
#include "test_dataset_util.hpp"

namespace fs = std::filesystem;
using lde::core::AgentKind;
using lde::core::Box3D;
using lde::core::ObjectClass;

namespace {

const fs::path kRoot = fs::path(LDE_TEST_DATA_DIR) / "io" / "opv2v";
constexpr double kDeg = std::numbers::pi / 180.0;

const lde::core::Object* find_object(const lde::core::Frame& f, int id) {
  for (const auto& o : f.objects)
    if (o.id == id) return &o;
  return nullptr;
}

}  // namespace

TEST(Opv2v, DetectsTheTree) {
  EXPECT_TRUE(lde::io::is_opv2v_root(kRoot));
  EXPECT_FALSE(lde::io::is_opv2v_root(kRoot / "train" / "2021_08_16_22_26_54" / "641"));
  EXPECT_FALSE(lde::io::is_opv2v_root(fs::path(LDE_TEST_DATA_DIR) / "io" / "pcd"));
  EXPECT_THROW(lde::io::Opv2vDataset(fs::path(LDE_TEST_DATA_DIR) / "io" / "pcd"), lde::UsageError);
}

TEST(Opv2v, SplitsFromFoldersAndNumericEgo) {
  lde::io::Opv2vDataset ds(kRoot);
  ASSERT_EQ(ds.size(), 4u);
  EXPECT_EQ(ds.split("train"), (std::vector<std::size_t>{0, 1}));
  EXPECT_EQ(ds.split("adaptation"), (std::vector<std::size_t>{0, 1}));
  EXPECT_EQ(ds.split("val"), (std::vector<std::size_t>{2}));
  EXPECT_EQ(ds.split("test"), (std::vector<std::size_t>{3}));
  EXPECT_THROW(ds.split("validate"), lde::UsageError);
  EXPECT_EQ(ds.info().domain, "opv2v");
  EXPECT_DOUBLE_EQ(ds.info().bev_range.x_max, 51.2);
  const auto f3 = ds.frame(3);
  ASSERT_EQ(f3.agents.size(), 2u);
  EXPECT_EQ(f3.agents[0].id, 3);  // numerically smallest, though "12" < "3" as strings
  EXPECT_EQ(f3.agents[1].id, 12);
  EXPECT_THROW(ds.frame(4), lde::UsageError);
}

TEST(Opv2v, FrameConvertsCarlaToRightHanded) {
  lde::io::Opv2vDataset ds(kRoot);
  const auto f = ds.frame(0);
  EXPECT_EQ(f.sequence, "2021_08_16_22_26_54");
  EXPECT_EQ(f.index, 68);
  EXPECT_DOUBLE_EQ(f.timestamp_s, 68 * 0.05);
  ASSERT_EQ(f.agents.size(), 3u);
  EXPECT_EQ(f.agents[0].id, 641);
  EXPECT_EQ(f.agents[1].id, 650);
  EXPECT_EQ(f.agents[2].id, 1000001);  // RSU folder -1
  EXPECT_EQ(f.agents[0].kind, AgentKind::vehicle);
  EXPECT_EQ(f.agents[2].kind, AgentKind::infrastructure);
  EXPECT_EQ(f.agents[0].lidar, lde::io::opv2v_default_lidar());

  // lidar_pose [x, y, z, roll, yaw, pitch] (CARLA, deg) → make_pose(x, −y, z, roll, −pitch, −yaw).
  auto near = [](const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
    return (a.matrix() - b.matrix()).cwiseAbs().maxCoeff() < 1e-12;
  };
  EXPECT_TRUE(near(f.agents[0].T_world_from_sensor, lde::core::make_pose(10, -20, 1.9, 0, 0, -90 * kDeg)));
  EXPECT_TRUE(near(f.agents[2].T_world_from_sensor,
                   lde::core::make_pose(0, 0, 6, 5 * kDeg, 10 * kDeg, -45 * kDeg)));
  // The flipped pose agrees with OpenCOOD's x_to_world on a point: CARLA sensor point p_c maps
  // to world w_c; ours must map (x, −y, z) to (w_x, −w_y, w_z). RSU: roll 5, yaw 45, pitch −10.
  {
    const double r = 5 * kDeg, y = 45 * kDeg, p = -10 * kDeg;
    Eigen::Matrix3d M;  // x_to_world's rotation (transformation_utils.py)
    M << std::cos(p) * std::cos(y), std::cos(y) * std::sin(p) * std::sin(r) - std::sin(y) * std::cos(r),
        -std::cos(y) * std::sin(p) * std::cos(r) - std::sin(y) * std::sin(r), std::sin(y) * std::cos(p),
        std::sin(y) * std::sin(p) * std::sin(r) + std::cos(y) * std::cos(r),
        -std::sin(y) * std::sin(p) * std::cos(r) + std::cos(y) * std::sin(r), std::sin(p),
        -std::cos(p) * std::sin(r), std::cos(p) * std::cos(r);
    const Eigen::Vector3d pc(1, 2, -6), w = M * pc + Eigen::Vector3d(0, 0, 6);
    const Eigen::Vector3d ours = f.agents[2].T_world_from_sensor * Eigen::Vector3d(1, -2, -6);
    EXPECT_NEAR(ours.x(), w.x(), 1e-12);
    EXPECT_NEAR(ours.y(), -w.y(), 1e-12);
    EXPECT_NEAR(ours.z(), w.z(), 1e-12);
  }
  // Points: y flipped, intensity from the red byte.
  const std::vector<float> want{10, 0.1f, -1.1f, 1.0f, 9.5f, -0.3f, -0.9f, 128.0f / 255.0f, 50, -50, 0, 0};
  ASSERT_EQ(f.agents[0].cloud.xyzi.size(), want.size());
  for (std::size_t i = 0; i < want.size(); ++i) EXPECT_FLOAT_EQ(f.agents[0].cloud.xyzi[i], want[i]) << i;

  // Objects: the union of both CAVs' vehicles, minus the learner's own body (641).
  ASSERT_EQ(f.objects.size(), 3u);
  EXPECT_EQ(f.objects[0].id, 650);
  EXPECT_EQ(f.objects[1].id, 700);
  EXPECT_EQ(f.objects[2].id, 712);
  EXPECT_EQ(find_object(f, 641), nullptr);
  const Box3D b700 = find_object(f, 700)->box_world;
  EXPECT_DOUBLE_EQ(b700.x, 10.1);
  EXPECT_DOUBLE_EQ(b700.y, -30.0);
  EXPECT_DOUBLE_EQ(b700.z, 0.8);
  EXPECT_DOUBLE_EQ(b700.l, 4.0);
  EXPECT_DOUBLE_EQ(b700.w, 1.8);
  EXPECT_DOUBLE_EQ(b700.h, 1.6);
  EXPECT_NEAR(b700.yaw, 30 * kDeg, 1e-12);
  EXPECT_NEAR(find_object(f, 712)->box_world.yaw, -std::numbers::pi, 1e-12);  // 180° → −π
  EXPECT_EQ(find_object(f, 700)->cls, ObjectClass::vehicle);
  // Own bodies: the learner's from 650's yaml, 650's from 641's; the RSU has none.
  ASSERT_TRUE(f.agents[0].box_world.has_value());
  EXPECT_DOUBLE_EQ(f.agents[0].box_world->l, 4.4);
  EXPECT_NEAR(f.agents[0].box_world->yaw, -90 * kDeg, 1e-12);
  ASSERT_TRUE(f.agents[1].box_world.has_value());
  EXPECT_DOUBLE_EQ(f.agents[1].box_world->x, 20.0);
  EXPECT_FALSE(f.agents[2].box_world.has_value());
  // Points per agent, counted in the clouds.
  EXPECT_EQ(find_object(f, 700)->points_per_agent, (std::vector<std::uint32_t>{2, 1, 0}));
  EXPECT_EQ(find_object(f, 712)->points_per_agent, (std::vector<std::uint32_t>{0, 1, 0}));
  EXPECT_EQ(find_object(f, 650)->points_per_agent, (std::vector<std::uint32_t>{0, 0, 0}));
}

TEST(Opv2v, AgentsWithoutTheTimestampAreLeftOut) {
  lde::io::Opv2vDataset ds(kRoot);
  const auto f = ds.frame(1);
  EXPECT_EQ(f.index, 70);
  ASSERT_EQ(f.agents.size(), 2u);  // the RSU has no 000070
  ASSERT_EQ(f.objects.size(), 1u);
  EXPECT_FALSE(f.agents[0].box_world.has_value());  // 650 does not list 641 at this timestamp
}

TEST(Opv2v, ObjTypeMapsToClass) {
  lde::io::Opv2vDataset ds(kRoot);
  const auto f = ds.frame(2);
  ASSERT_EQ(f.objects.size(), 1u);
  EXPECT_EQ(f.objects[0].cls, ObjectClass::vehicle);
  EXPECT_EQ(f.objects[0].type, "truck");
  EXPECT_EQ(f.objects[0].points_per_agent, (std::vector<std::uint32_t>{1}));
}

TEST(Opv2v, MissingRootSplitsFall8to1to1) {
  const fs::path tmp = lde::test::temp_dir("opv2v_flat");
  for (int s = 0; s < 10; ++s)
    fs::copy(kRoot / "validate" / "2021_09_09_13_20_58", tmp / fmt::format("2021_01_{:02d}", s), fs::copy_options::recursive);
  lde::io::Opv2vDataset ds(tmp);
  EXPECT_EQ(ds.size(), 10u);
  EXPECT_EQ(ds.split("train").size(), 8u);
  EXPECT_EQ(ds.split("val"), (std::vector<std::size_t>{8}));
  EXPECT_EQ(ds.split("test"), (std::vector<std::size_t>{9}));
  fs::remove_all(tmp);
}

TEST(Opv2vMalformed, ErrorsNameTheFileAndKey) {
  const fs::path tmp = lde::test::temp_dir("opv2v_bad");
  fs::copy(kRoot, tmp, fs::copy_options::recursive);
  const fs::path y641 = tmp / "train" / "2021_08_16_22_26_54" / "641" / "000068.yaml";
  const std::string good = lde::test::read_text(y641);
  lde::io::Opv2vDataset ds(tmp);
  auto expect = [&](const std::string& from, const std::string& to, const std::string& field) {
    std::string s = good;
    ASSERT_NE(s.find(from), std::string::npos) << from;
    s.replace(s.find(from), from.size(), to);
    lde::test::write_text(y641, s);
    lde::test::expect_data_error([&] { ds.frame(0); }, "641/000068.yaml", field);
  };
  expect("lidar_pose: [10.0, 20.0, 1.9, 0.0, 90.0, 0.0]", "", "lidar_pose");
  expect("lidar_pose: [10.0, 20.0, 1.9, 0.0, 90.0, 0.0]", "lidar_pose: [10.0, 20.0, 1.9]", "lidar_pose");
  expect("lidar_pose: [10.0, 20.0, 1.9, 0.0, 90.0, 0.0]", "lidar_pose: [10.0, east, 1.9, 0.0, 90.0, 0.0]",
         "lidar_pose[1]");
  expect("    extent: [2.25, 1.0, 0.75]\n", "", "vehicles.650.extent");
  expect("extent: [2.25, 1.0, 0.75]", "extent: wide", "vehicles.650.extent");
  expect("extent: [2.25, 1.0, 0.75]", "extent: [2.25, -1.0, 0.75]", "vehicles.650.extent");
  expect("  700:", "  car7:", "vehicles.car7");
  expect("vehicles:", "vehicle:", "vehicles");
  lde::test::write_text(y641, good);
  EXPECT_NO_THROW(ds.frame(0));
  // Truncated binary PCD.
  const fs::path pcd = tmp / "train" / "2021_08_16_22_26_54" / "650" / "000068.pcd";
  lde::core::PointCloud c;
  c.xyzi = {1, 2, 3, 0.5f, 4, 5, 6, 0.25f};
  std::string bin = lde::io::encode_pcd(c);
  lde::test::write_text(pcd, bin.substr(0, bin.size() - 5));
  lde::test::expect_data_error([&] { ds.frame(0); }, "650/000068.pcd", "DATA");
  fs::remove_all(tmp);
}

// ---------------------------------------------------------------------------------------------
// Export → read back

TEST(Opv2vExport, RoundTripGivesTheSameFrames) {
  const auto frames = lde::test::hand_built_frames();
  lde::test::VectorDataset ds(frames, {{"train", {0, 1}}, {"val", {2}}, {"test", {}}});
  const fs::path out = lde::test::temp_dir("opv2v_export") / "out";
  lde::io::export_opv2v(ds, out, {.progress = {.mode = lde::ProgressOptions::Mode::silent}});
  EXPECT_TRUE(fs::exists(out / "train" / "seq_a" / "0" / "000007.yaml"));
  EXPECT_TRUE(fs::exists(out / "validate" / "seq_b"));
  EXPECT_FALSE(fs::exists(fs::path(out.string() + ".partial")));
  // The infrastructure agent (id 1) gets a negative folder, the CAVs keep theirs.
  EXPECT_TRUE(fs::exists(out / "train" / "seq_a" / "-1" / "000007.pcd"));
  EXPECT_TRUE(fs::exists(out / "train" / "seq_a" / "2" / "000007.pcd"));

  lde::io::Opv2vDataset back(out);
  ASSERT_EQ(back.size(), frames.size());
  EXPECT_EQ(back.split("train"), (std::vector<std::size_t>{0, 1}));
  EXPECT_EQ(back.split("val"), (std::vector<std::size_t>{2}));
  EXPECT_EQ(back.info().domain, "handmade");
  EXPECT_DOUBLE_EQ(back.info().bev_range.y_min, -40.0);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    SCOPED_TRACE(i);
    lde::test::expect_same_frame(back.frame(i), frames[i], /*box_tol=*/1e-9);
  }
  // A second export onto an existing directory is refused unless asked to overwrite.
  EXPECT_THROW(lde::io::export_opv2v(ds, out, {.progress = {.mode = lde::ProgressOptions::Mode::silent}}),
               lde::IoError);
  EXPECT_NO_THROW(lde::io::export_opv2v(
      ds, out, {.overwrite = true, .progress = {.mode = lde::ProgressOptions::Mode::silent}}));
  fs::remove_all(out.parent_path());
}

TEST(Opv2vExport, WrittenFilesFollowOpenCoodConventions) {
  const auto frames = lde::test::hand_built_frames();
  lde::test::VectorDataset ds(frames, {{"train", {0, 1, 2}}});
  const fs::path out = lde::test::temp_dir("opv2v_conv") / "out";
  lde::io::export_opv2v(ds, out, {.progress = {.mode = lde::ProgressOptions::Mode::silent}});
  const fs::path dir = out / "train" / "seq_a" / "0";
  // PCD: binary, x y z intensity rgb, y flipped.
  lde::io::PcdReadInfo info;
  auto cloud = lde::io::read_pcd(dir / "000007.pcd", {}, &info);
  EXPECT_EQ(info.header.encoding, lde::io::PcdEncoding::binary);
  ASSERT_EQ(info.header.fields.size(), 5u);
  EXPECT_EQ(info.header.fields[3].name, "intensity");
  EXPECT_EQ(info.header.fields[4].name, "rgb");
  EXPECT_FLOAT_EQ(cloud.xyzi[1], -frames[0].agents[0].cloud.xyzi[1]);
  // YAML: vehicles with CARLA's left-handed location/center/extent/angle.
  const std::string y = lde::test::read_text(dir / "000007.yaml");
  EXPECT_NE(y.find("lidar_pose: ["), std::string::npos);
  const auto& o = frames[0].objects[0];  // vehicle 100
  const std::string loc = "location: [" + lde::test::yaml_num(o.box_world.x) + ", " +
                          lde::test::yaml_num(-o.box_world.y) + ", ";
  EXPECT_NE(y.find(loc), std::string::npos) << y;
  EXPECT_NE(y.find("extent: [" + lde::test::yaml_num(o.box_world.l / 2)), std::string::npos) << y;
  // The pedestrian is not among the vehicles (OpenCOOD treats every entry as a vehicle).
  EXPECT_EQ(y.find("  300:\n    angle"), std::string::npos) << y;
  fs::remove_all(out.parent_path());
}

TEST(Opv2vExport, InfrastructureLearnerIsRefused) {
  auto frames = lde::test::hand_built_frames();
  std::swap(frames[0].agents[0], frames[0].agents[1]);  // the RSU becomes the learner
  lde::test::VectorDataset ds({frames[0]}, {{"train", {0}}});
  const fs::path out = lde::test::temp_dir("opv2v_infra") / "out";
  EXPECT_THROW(lde::io::export_opv2v(ds, out, {.progress = {.mode = lde::ProgressOptions::Mode::silent}}),
               lde::UsageError);
  fs::remove_all(out.parent_path());
}
