#include "lde/io/v2xsim.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <optional>
#include <unordered_map>
#include <unordered_set>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/object_points.hpp"
#include "reader_util.hpp"

namespace lde::io {

namespace fs = std::filesystem;
using rd::Json;

namespace {

constexpr std::size_t kValuesPerPoint = 5;  // x, y, z, intensity, ring (float32)
const char* const kTables[] = {"scene",    "sample",          "sample_data",       "ego_pose", "calibrated_sensor",
                               "sensor",   "sample_annotation", "instance",        "category"};

struct Table {
  fs::path path;
  nlohmann::json doc;
  std::unordered_map<std::string, std::size_t> by_token;

  Json row(std::size_t i) const { return Json(doc[i], path.string(), fmt::format("[{}]", i)); }
  std::size_t size() const { return doc.size(); }
  // The row a foreign key points at; DataError naming the referring field if it dangles.
  Json get(const Json& key) const {
    const std::string t = key.str();
    auto it = by_token.find(t);
    if (it == by_token.end()) key.fail(fmt::format("no row with token '{}' in {}", t, path.filename().string()));
    return row(it->second);
  }
};

Table load_table(const fs::path& dir, const std::string& name) {
  Table t;
  t.path = dir / (name + ".json");
  t.doc = rd::load_json(t.path);
  const Json top(t.doc, t.path.string(), "");
  for (std::size_t i = 0, n = top.size(); i < n; ++i) {
    const Json r = t.row(i);
    if (!t.by_token.emplace(r.at("token").str(), i).second) r.at("token").fail("duplicate token");
  }
  return t;
}

// [w, x, y, z] → rotation (normalised; a zero quaternion is an error).
Eigen::Quaterniond quaternion(const Json& j) {
  if (j.size() != 4) j.fail(fmt::format("expected a quaternion [w, x, y, z], got {} values", j.size()));
  Eigen::Quaterniond q(j[0].number(), j[1].number(), j[2].number(), j[3].number());
  const double n = q.norm();
  if (std::abs(n - 1.0) > 1e-3) j.fail(fmt::format("not a unit quaternion (norm {:.6f})", n));
  return q.normalized();
}

Eigen::Isometry3d pose_of(const Json& row) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = quaternion(row.at("rotation")).toRotationMatrix();
  T.translation() = row.at("translation").vec3();
  return T;
}

struct ClassType {
  core::ObjectClass cls;
  std::string type;
};

bool starts_with(const std::string& s, const std::string& p) { return s.rfind(p, 0) == 0; }

// nullopt: a category we do not model.
std::optional<ClassType> class_of(const Json& name_field) {
  const std::string n = name_field.str();
  const auto last = n.substr(n.rfind('.') + 1);
  if (n == "vehicle.bicycle" || n == "vehicle.motorcycle" || n == "bicycle" || n == "motorcycle" || n == "cyclist")
    return ClassType{core::ObjectClass::cyclist, last};
  if (starts_with(n, "vehicle.") || n == "car" || n == "truck" || n == "bus" || n == "van")
    return ClassType{core::ObjectClass::vehicle, last};
  if (starts_with(n, "human.pedestrian") || n == "pedestrian") return ClassType{core::ObjectClass::pedestrian, "pedestrian"};
  if (starts_with(n, "movable_object.") || starts_with(n, "static_object.") || starts_with(n, "animal") ||
      starts_with(n, "flat.") || starts_with(n, "static.") || n == "noise")
    return std::nullopt;
  name_field.fail(fmt::format("unknown category '{}'", n));
}

// "LIDAR_TOP_id_3" → 3.
std::optional<int> lidar_agent(const std::string& channel) {
  const std::string prefix = "LIDAR_TOP_id_";
  if (!starts_with(channel, prefix)) return std::nullopt;
  auto k = rd::parse_int(channel.substr(prefix.size()));
  if (!k || *k < 0) return std::nullopt;
  return static_cast<int>(*k);
}

}  // namespace

core::LidarSpec v2xsim_default_lidar() {
  core::LidarSpec s;
  s.vertical_angles_deg = core::LidarSpec::uniform_angles(32, 10.0, -30.0);
  s.azimuth_steps = 1024;
  s.horizontal_fov_deg = 360.0;
  s.range_m = 70.0;
  s.mount_height_m = 1.7;
  s.range_noise_m = 0.0;
  s.dropout = 0.0;
  return s;
}

namespace {
std::optional<fs::path> table_dir(const fs::path& root, const std::string& version) {
  std::error_code ec;
  auto ok = [&](const fs::path& d) {
    return fs::is_regular_file(d / "scene.json", ec) && fs::is_regular_file(d / "sample.json", ec) &&
           fs::is_regular_file(d / "sample_data.json", ec);
  };
  if (!version.empty()) return ok(root / version) ? std::optional<fs::path>(root / version) : std::nullopt;
  if (!fs::is_directory(root, ec)) return std::nullopt;
  for (const auto& name : rd::list_dirs(root))
    if (ok(root / name)) return root / name;
  return std::nullopt;
}
}  // namespace

bool is_v2xsim_root(const fs::path& root) { return table_dir(root, "").has_value(); }

V2xSimDataset::V2xSimDataset(fs::path root, V2xSimOptions options)
    : core::IndexedDataset(root.string()), root_(std::move(root)), options_(std::move(options)) {
  set_info({root_.string(), "v2xsim", options_.bev_range});
  const auto dir = table_dir(root_, options_.version);
  if (!dir)
    throw UsageError(fmt::format("{}: not a V2X-Sim root (a folder{} with scene.json, sample.json, sample_data.json)",
                                 root_.string(), options_.version.empty() ? "" : " " + options_.version));
  std::map<std::string, Table> t;
  for (const char* name : kTables) t.emplace(name, load_table(*dir, name));
  const Table &scene = t.at("scene"), &sample = t.at("sample"), &sdata = t.at("sample_data"),
              &ego = t.at("ego_pose"), &calib = t.at("calibrated_sensor"), &sensor = t.at("sensor"),
              &ann = t.at("sample_annotation"), &instance = t.at("instance"), &category = t.at("category");

  // Key-frame LiDAR rows per sample.
  std::unordered_map<std::string, std::vector<AgentRef>> agents_of;
  for (std::size_t i = 0; i < sdata.size(); ++i) {
    const Json r = sdata.row(i);
    const Json cs = calib.get(r.at("calibrated_sensor_token"));
    const std::string channel = sensor.get(cs.at("sensor_token")).at("channel").str();
    const auto k = lidar_agent(channel);
    if (!k) continue;
    if (auto kf = r.find("is_key_frame"); kf && !kf->boolean()) continue;
    AgentRef a;
    a.k = *k;
    const Json filename = r.at("filename");
    a.file = root_ / filename.str();
    a.listed_in = filename.file();
    a.listed_as = filename.path();
    const Eigen::Isometry3d T_ego_from_sensor = pose_of(cs);
    a.T_world_from_sensor = pose_of(ego.get(r.at("ego_pose_token"))) * T_ego_from_sensor;
    a.mount_height_m = T_ego_from_sensor.translation().z();
    auto& list = agents_of[r.at("sample_token").str()];
    for (const auto& other : list)
      if (other.k == a.k) r.fail(fmt::format("a second key-frame {} for the same sample", channel));
    list.push_back(std::move(a));
  }
  // Annotations per sample.
  std::unordered_map<std::string, std::vector<ObjectRef>> objects_of;
  std::unordered_map<std::string, std::unordered_set<std::string>> instances_of;
  for (std::size_t i = 0; i < ann.size(); ++i) {
    const Json r = ann.row(i);
    const Json inst_token = r.at("instance_token");
    const Json inst = instance.get(inst_token);
    auto ct = class_of(category.get(inst.at("category_token")).at("name"));
    if (!ct) continue;
    const std::string sample_token = r.at("sample_token").str();
    if (!instances_of[sample_token].insert(inst_token.str()).second) continue;  // one box per instance
    const Json size = r.at("size");
    const Eigen::Vector3d wlh = size.vec3();
    if (wlh.minCoeff() < 0) size.fail("negative size");
    const Eigen::Vector3d c = r.at("translation").vec3();
    const Eigen::Matrix3d R = quaternion(r.at("rotation")).toRotationMatrix();
    ObjectRef o;
    o.id = static_cast<int>(instance.by_token.at(inst_token.str()));
    o.cls = ct->cls;
    o.type = ct->type;
    o.box = core::Box3D{c.x(), c.y(), c.z(), wlh[1], wlh[0], wlh[2], std::atan2(R(1, 0), R(0, 0))}.normalized();
    objects_of[sample_token].push_back(o);
  }
  // Scenes and their samples in order.
  std::vector<std::string> scene_names;
  std::map<std::string, std::vector<std::size_t>> by_scene;  // frame indices
  for (std::size_t s = 0; s < scene.size(); ++s) {
    const Json sc = scene.row(s);
    const std::string name = sc.at("name").str();
    scene_names.push_back(name);
    std::string token = sc.at("first_sample_token").str();
    Json key = sc.at("first_sample_token");
    std::unordered_set<std::string> seen;
    int ordinal = 0;
    while (!token.empty()) {
      if (!seen.insert(token).second) key.fail("the sample chain loops");
      const Json smp = sample.get(key);
      FrameRef f;
      f.scene = name;
      f.index = ordinal++;
      f.timestamp_s = smp.at("timestamp").number() * options_.timestamp_unit_s;
      if (auto it = agents_of.find(token); it != agents_of.end()) f.agents = it->second;
      if (auto it = objects_of.find(token); it != objects_of.end()) f.objects = it->second;
      auto learner_first = [&](const AgentRef& a, const AgentRef& b) {
        const bool ra = a.k == options_.rsu_agent, rb = b.k == options_.rsu_agent;
        if (ra != rb) return rb;  // the RSU last
        return a.k < b.k;
      };
      std::sort(f.agents.begin(), f.agents.end(), learner_first);
      if (f.agents.empty() || f.agents.front().k == options_.rsu_agent) {
        log().warn("{}: sample {} of scene {} has no vehicle LiDAR; skipped", dir->string(), token, name);
      } else {
        by_scene[name].push_back(frames_.size());
        frames_.push_back(std::move(f));
      }
      key = smp.at("next");
      token = key.str();
    }
  }
  // 8:1:1 by scene.
  std::map<std::string, std::vector<std::size_t>> splits;
  const auto assign = core::split_of_sequences(scene_names.size());
  for (std::size_t s = 0; s < scene_names.size(); ++s)
    for (std::size_t i : by_scene[scene_names[s]]) splits[assign[s]].push_back(i);
  for (const char* s : {"train", "val", "test"}) {
    std::vector<std::size_t>& idx = splits[s];
    std::sort(idx.begin(), idx.end());
    add_split(s, std::move(idx));
  }
}

core::Frame V2xSimDataset::frame(std::size_t i) const {
  if (i >= frames_.size())
    throw UsageError(fmt::format("{}: frame {} out of range ({} frames)", root_.string(), i, frames_.size()));
  const FrameRef& ref = frames_[i];
  core::Frame frame;
  frame.sequence = ref.scene;
  frame.index = ref.index;
  frame.timestamp_s = ref.timestamp_s;
  for (const auto& a : ref.agents) {
    core::AgentFrame af;
    af.id = a.k;
    af.kind = a.k == options_.rsu_agent ? core::AgentKind::infrastructure : core::AgentKind::vehicle;
    af.lidar = options_.lidar;
    if (a.mount_height_m > 0) af.lidar.mount_height_m = a.mount_height_m;
    af.T_world_from_sensor = a.T_world_from_sensor;
    // A sweep that sample_data.json names but that is not there is that row's fault: name it
    // (read_file would name only the path).
    std::error_code ec;
    if (!fs::is_regular_file(a.file, ec))
      throw DataError(a.listed_in, a.listed_as,
                      fmt::format("'{}': {}", a.file.string(),
                                  fs::exists(a.file, ec) ? "not a regular file" : "no such file"));
    const std::string bytes = read_file(a.file);
    const std::size_t stride = kValuesPerPoint * sizeof(float);
    if (bytes.size() % stride != 0)
      throw DataError(a.file.string(), "size",
                      fmt::format("{} bytes is not a whole number of {}-float points", bytes.size(), kValuesPerPoint));
    const std::size_t n = bytes.size() / stride;
    af.cloud.xyzi.reserve(4 * n);
    std::size_t dropped = 0;
    for (std::size_t p = 0; p < n; ++p) {
      float v[kValuesPerPoint];
      std::memcpy(v, bytes.data() + p * stride, stride);
      if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2]) || !std::isfinite(v[3])) {
        ++dropped;
        continue;
      }
      af.cloud.xyzi.insert(af.cloud.xyzi.end(), v, v + 4);
    }
    if (dropped) log().debug("{}: dropped {} non-finite points", a.file.string(), dropped);
    frame.agents.push_back(std::move(af));
  }
  // An annotated vehicle around an agent's sensor (BEV) is that agent's body.
  std::vector<bool> is_learner_body(ref.objects.size(), false);
  for (std::size_t k = 0; k < frame.agents.size(); ++k) {
    auto& agent = frame.agents[k];
    if (agent.kind != core::AgentKind::vehicle) continue;
    const Eigen::Vector3d s = agent.T_world_from_sensor.translation();
    for (std::size_t o = 0; o < ref.objects.size(); ++o) {
      const auto& obj = ref.objects[o];
      if (obj.cls == core::ObjectClass::vehicle && obj.box.contains_bev(s.x(), s.y())) {
        agent.box_world = obj.box;
        if (k == 0) is_learner_body[o] = true;
        break;
      }
    }
  }
  for (std::size_t o = 0; o < ref.objects.size(); ++o) {
    if (is_learner_body[o]) continue;
    core::Object obj;
    obj.id = ref.objects[o].id;
    obj.cls = ref.objects[o].cls;
    obj.type = ref.objects[o].type;
    obj.box_world = ref.objects[o].box;
    frame.objects.push_back(std::move(obj));
  }
  if (options_.count_points) count_object_points(frame);
  else
    for (auto& o : frame.objects) o.points_per_agent.assign(frame.agents.size(), 0);
  return frame;
}

}  // namespace lde::io
