#pragma once
// Helpers shared by the dataset-reader tests: temporary directories, text files, an in-memory
// Dataset, hand-built frames with asymmetric values, and frame comparison.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"
#include "lde/core/error.hpp"

namespace lde::test {

namespace fs = std::filesystem;

/// A fresh empty directory under the build tree.
inline fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::path(LDE_BINARY_DIR) / "test_tmp" / fmt::format("{}_{}", name, ::getpid());
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

inline std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

inline void write_text(const fs::path& p, const std::string& s) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out << s;
}

/// Shortest text of a double with a '.', as the OPV2V exporter writes numbers.
inline std::string yaml_num(double v) {
  std::string s = fmt::format("{}", v);
  const auto e = s.find_first_of("eE");
  if (s.find('.') == std::string::npos) {
    if (e == std::string::npos) s += ".0";
    else s.insert(e, ".0");
  }
  return s;
}

/// Expects `f()` to throw DataError whose path contains `source` and whose field is `field`.
template <typename F>
void expect_data_error(F&& f, const std::string& source, const std::string& field) {
  try {
    f();
    ADD_FAILURE() << "no error; expected DataError on " << field;
  } catch (const DataError& e) {
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_NE(e.path().find(source), std::string::npos) << e.what();
  }
}

/// Frames held in memory, with given splits.
class VectorDataset final : public core::Dataset {
 public:
  VectorDataset(std::vector<core::Frame> frames, std::map<std::string, std::vector<std::size_t>> splits,
                core::DatasetInfo info = {"handmade-set", "handmade", {-60.0, 60.0, -40.0, 40.0}})
      : frames_(std::move(frames)), splits_(std::move(splits)), info_(std::move(info)) {}
  core::DatasetInfo info() const override { return info_; }
  std::size_t size() const override { return frames_.size(); }
  core::Frame frame(std::size_t i) const override { return frames_.at(i); }
  std::vector<std::string> split_names() const override {
    std::vector<std::string> out;
    for (const auto& [k, v] : splits_) out.push_back(k);
    return out;
  }

 protected:
  std::vector<std::size_t> split_indices(const std::string& name) const override {
    auto it = splits_.find(name);
    if (it == splits_.end()) throw UsageError("no split " + name);
    return it->second;
  }

 private:
  std::vector<core::Frame> frames_;
  std::map<std::string, std::vector<std::size_t>> splits_;
  core::DatasetInfo info_;
};

/// Three frames (seq_a 7 and 8, seq_b 0): a learner vehicle (id 0), an RSU (id 1, rolled and
/// pitched) and a CAV (id 2); vehicles, a truck, a pedestrian and a cyclist; asymmetric values.
inline std::vector<core::Frame> hand_built_frames() {
  std::vector<core::Frame> out;
  const double kDeg = std::numbers::pi / 180.0;
  for (int k = 0; k < 3; ++k) {
    core::Frame f;
    f.sequence = k < 2 ? "seq_a" : "seq_b";
    f.index = k < 2 ? 7 + k : 0;
    f.timestamp_s = 0.7 + 0.1 * k + 1e-7;
    core::AgentFrame learner;
    learner.id = 0;
    learner.kind = core::AgentKind::vehicle;
    learner.T_world_from_sensor = core::make_pose(12.5 + k, -3.25, 1.9, 0.01, -0.02, 0.7 + 0.05 * k);
    learner.lidar.vertical_angles_deg = core::LidarSpec::uniform_angles(40, 15.0, -25.0);
    learner.lidar.range_m = 100.0;
    learner.lidar.dropout = 0.1;
    learner.box_world = core::Box3D{12.4 + k, -3.2, 0.75, 4.6, 1.9, 1.5, 0.7 + 0.05 * k};
    for (int p = 0; p < 50; ++p)
      learner.cloud.xyzi.insert(learner.cloud.xyzi.end(),
                                {0.37f * p - 3.1f, -0.11f * p + 0.05f * k, -1.2f + 0.013f * p, 0.02f * p});
    core::AgentFrame rsu;
    rsu.id = 1;
    rsu.kind = core::AgentKind::infrastructure;
    rsu.T_world_from_sensor = core::make_pose(30.0, 15.0, 6.0, 2 * kDeg, 8 * kDeg, -2.4);
    rsu.lidar.vertical_angles_deg = core::LidarSpec::uniform_angles(128, 0.0, -40.0);
    rsu.lidar.horizontal_fov_deg = 120.0;
    rsu.lidar.range_m = 150.0;
    rsu.lidar.mount_height_m = 6.0;
    rsu.cloud.xyzi = {5.5f, -1.25f, -5.9f, 0.9f, 20.0f, 3.0f, -6.0f, 0.0f};
    core::AgentFrame cav;
    cav.id = 2;
    cav.kind = core::AgentKind::vehicle;
    cav.T_world_from_sensor = core::make_pose(-8.0, 4.0, 1.8, 0, 0, -1.1);
    cav.lidar = learner.lidar;
    cav.box_world = core::Box3D{-8.1, 4.05, 0.8, 4.4, 1.8, 1.6, -1.1};
    cav.cloud.xyzi = {1.0f, 2.0f, -1.5f, 0.25f};
    f.agents = {learner, rsu, cav};
    auto obj = [](int id, core::ObjectClass c, std::string type, core::Box3D b, std::vector<std::uint32_t> pts) {
      core::Object o;
      o.id = id;
      o.cls = c;
      o.type = std::move(type);
      o.box_world = b;
      o.points_per_agent = std::move(pts);
      return o;
    };
    f.objects = {obj(100, core::ObjectClass::vehicle, "car", {20.3 + k, -7.7, 0.78, 4.41, 1.83, 1.56, 0.3}, {12, 0, 3}),
                 obj(101, core::ObjectClass::vehicle, "truck", {-15.0, 22.2, 1.6, 8.2, 2.5, 3.2, -2.9}, {0, 41, 0}),
                 obj(300, core::ObjectClass::pedestrian, "pedestrian", {3.0, 9.0, 0.9, 0.6, 0.5, 1.8, 1.2}, {5, 1, 0}),
                 obj(301, core::ObjectClass::cyclist, "cyclist", {6.0, -9.5, 0.85, 1.8, 0.6, 1.7, -0.4}, {2, 0, 7})};
    if (k == 2) f.objects.pop_back();
    out.push_back(std::move(f));
  }
  return out;
}

/// `got` equals `want`: clouds exactly, poses and boxes within `box_tol`, objects matched by id.
inline void expect_same_frame(const core::Frame& got, const core::Frame& want, double box_tol) {
  EXPECT_EQ(got.sequence, want.sequence);
  EXPECT_EQ(got.index, want.index);
  EXPECT_EQ(got.timestamp_s, want.timestamp_s);
  auto box_near = [&](const core::Box3D& a, const core::Box3D& b) {
    EXPECT_NEAR(a.x, b.x, box_tol);
    EXPECT_NEAR(a.y, b.y, box_tol);
    EXPECT_NEAR(a.z, b.z, box_tol);
    EXPECT_NEAR(a.l, b.l, box_tol);
    EXPECT_NEAR(a.w, b.w, box_tol);
    EXPECT_NEAR(a.h, b.h, box_tol);
    EXPECT_NEAR(core::normalize_angle(a.yaw - b.yaw), 0.0, box_tol);
  };
  ASSERT_EQ(got.agents.size(), want.agents.size());
  for (std::size_t a = 0; a < want.agents.size(); ++a) {
    SCOPED_TRACE("agent " + std::to_string(a));
    const auto& g = got.agents[a];
    const auto& w = want.agents[a];
    EXPECT_EQ(g.id, w.id);
    EXPECT_EQ(g.kind, w.kind);
    EXPECT_LT((g.T_world_from_sensor.matrix() - w.T_world_from_sensor.matrix()).cwiseAbs().maxCoeff(), box_tol);
    EXPECT_EQ(g.lidar, w.lidar);
    EXPECT_TRUE(g.cloud == w.cloud) << g.cloud.size() << " vs " << w.cloud.size() << " points";
    ASSERT_EQ(g.box_world.has_value(), w.box_world.has_value());
    if (w.box_world) box_near(*g.box_world, *w.box_world);
  }
  ASSERT_EQ(got.objects.size(), want.objects.size());
  std::map<int, const core::Object*> by_id;
  for (const auto& o : got.objects) by_id[o.id] = &o;
  for (const auto& w : want.objects) {
    SCOPED_TRACE("object " + std::to_string(w.id));
    ASSERT_TRUE(by_id.count(w.id));
    const auto& g = *by_id[w.id];
    EXPECT_EQ(g.cls, w.cls);
    EXPECT_EQ(g.type, w.type);
    box_near(g.box_world, w.box_world);
    EXPECT_EQ(g.points_per_agent, w.points_per_agent);
  }
}

}  // namespace lde::test
