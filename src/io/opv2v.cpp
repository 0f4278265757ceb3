#include "lde/io/opv2v.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <set>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/object_points.hpp"
#include "lde/io/pcd.hpp"
#include "reader_util.hpp"

namespace lde::io {

namespace fs = std::filesystem;
using rd::Yaml;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr int kLdeYamlVersion = 1;  // version of the `lde` map our exporter adds
// Agent ids are non-negative everywhere in LDE (the native format requires it); V2XSet's RSU
// folders −1, −2, ... become agents 1000001, 1000002, ... (vehicle ids are CARLA actor ids, far
// smaller).
constexpr int kInfrastructureIdBase = 1000000;

int agent_id_of_folder(int folder, const fs::path& dir) {
  if (folder >= 0) {
    if (folder > kInfrastructureIdBase)
      throw DataError(dir.string(), "", fmt::format("vehicle id {} collides with the ids given to RSUs", folder));
    return folder;
  }
  if (folder < -kInfrastructureIdBase) throw DataError(dir.string(), "", "RSU id out of range");
  return kInfrastructureIdBase - folder;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool is_agent_dir(const fs::path& d) {
  if (!rd::parse_int(d.filename().string())) return false;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(d, ec)) {
    if (ends_with(e.path().filename().string(), ".yaml")) return true;
  }
  return false;
}

bool is_scenario_dir(const fs::path& d) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(d, ec)) {
    std::error_code ec2;
    if (e.is_directory(ec2) && is_agent_dir(e.path())) return true;
  }
  return false;
}

std::string split_of_folder(const std::string& folder) {
  if (folder == "train") return "train";
  if (folder == "validate" || folder == "validation" || folder == "val") return "val";
  if (folder == "test") return "test";
  return folder;
}

std::string folder_of_split(const std::string& split) {
  if (split == "val") return "validate";
  return split;
}

// CARLA (left-handed) pose [x, y, z, roll, yaw, pitch] in degrees → ours.
Eigen::Isometry3d pose_from_carla(const std::vector<double>& p) {
  return core::make_pose(p[0], -p[1], p[2], p[3] * kDeg, -p[5] * kDeg, -p[4] * kDeg);
}

// Ours → CARLA [x, y, z, roll, yaw, pitch] in degrees.
std::vector<double> pose_to_carla(const Eigen::Isometry3d& T) {
  const Eigen::Matrix3d R = T.linear();
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
  const double roll = std::atan2(R(2, 1), R(2, 2));
  const Eigen::Vector3d t = T.translation();
  return {t.x(), -t.y(), t.z(), roll / kDeg, -yaw / kDeg, -pitch / kDeg};
}

// An OPV2V box entry {location, center, extent, angle} → ours (world frame).
std::optional<core::Box3D> box_from_carla(const Yaml& e) {
  const auto loc = e.at("location").numbers(3);
  const auto ctr = e.at("center").numbers(3);
  const auto ext = e.at("extent").numbers(3);
  const auto ang = e.at("angle").numbers(3);
  for (int i = 0; i < 3; ++i)
    if (ext[i] < 0) e.at("extent").fail("negative half size");
  if (ext[0] == 0 || ext[1] == 0 || ext[2] == 0) return std::nullopt;
  core::Box3D b;
  b.x = loc[0] + ctr[0];
  b.y = -(loc[1] + ctr[1]);
  b.z = loc[2] + ctr[2];
  b.l = 2 * ext[0];
  b.w = 2 * ext[1];
  b.h = 2 * ext[2];
  b.yaw = core::normalize_angle(-ang[1] * kDeg);
  return b;
}

struct ClassType {
  core::ObjectClass cls;
  std::string type;
};

// `obj_type` of OpenCOOD forks (car, van, truck, bus, bicycle, ...).
ClassType class_of_obj_type(const Yaml& node) {
  std::string t = node.str();
  std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return std::tolower(c); });
  auto has = [&](const char* s) { return t.find(s) != std::string::npos; };
  if (has("bicycle") || has("bike") || has("motorcycle") || has("cyclist") || has("rider"))
    return {core::ObjectClass::cyclist, t};
  if (has("pedestrian") || has("walker")) return {core::ObjectClass::pedestrian, t};
  if (has("car") || has("van") || has("truck") || has("bus") || has("suv") || has("vehicle"))
    return {core::ObjectClass::vehicle, t};
  node.fail(fmt::format("unknown object type '{}'", t));
}

core::LidarSpec lidar_from_yaml(const Yaml& y) {
  core::LidarSpec s;
  const Yaml angles = y.at("vertical_angles_deg");
  s.vertical_angles_deg.resize(angles.size());
  for (std::size_t i = 0; i < s.vertical_angles_deg.size(); ++i) s.vertical_angles_deg[i] = angles[i].number();
  s.azimuth_steps = static_cast<int>(y.at("azimuth_steps").integer());
  s.horizontal_fov_deg = y.at("horizontal_fov_deg").number();
  s.range_m = y.at("range_m").number();
  s.mount_height_m = y.at("mount_height_m").number();
  s.range_noise_m = y.at("range_noise_m").number();
  s.dropout = y.at("dropout").number();
  return s;
}

struct AgentFile {
  int folder_id = 0;
  std::optional<Yaml> lde;
  core::AgentFrame agent;
  std::map<int, std::uint32_t> points;  // from lde.points
  bool has_points = false;
  int order = 0;
};

}  // namespace

core::LidarSpec opv2v_default_lidar() {
  core::LidarSpec s;
  s.vertical_angles_deg = core::LidarSpec::uniform_angles(64, 2.0, -24.9);
  s.azimuth_steps = 1024;
  s.horizontal_fov_deg = 360.0;
  s.range_m = 120.0;
  s.mount_height_m = 1.9;
  s.range_noise_m = 0.02;
  s.dropout = 0.0;
  return s;
}

bool is_opv2v_root(const fs::path& root) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) return false;
  for (const auto& e : fs::directory_iterator(root, ec)) {
    std::error_code ec2;
    if (!e.is_directory(ec2)) continue;
    if (is_scenario_dir(e.path())) return true;
    for (const auto& s : fs::directory_iterator(e.path(), ec2)) {
      std::error_code ec3;
      if (s.is_directory(ec3) && is_scenario_dir(s.path())) return true;
    }
  }
  return false;
}

Opv2vDataset::Opv2vDataset(fs::path root, Opv2vOptions options)
    : core::IndexedDataset(root.string()), root_(std::move(root)), options_(std::move(options)) {
  if (!is_opv2v_root(root_))
    throw UsageError(fmt::format("{}: not an OPV2V tree (split/scenario/agent/timestamp.yaml)", root_.string()));
  core::DatasetInfo info{root_.string(), "opv2v", options_.bev_range};
  const fs::path meta = root_ / "lde_dataset.yaml";
  if (fs::exists(meta)) {
    const Yaml y = rd::load_yaml(meta);
    if (auto d = y.find("domain")) info.domain = d->str();
    if (auto b = y.find("bev_range")) {
      const auto v = b->numbers(4);
      info.bev_range = {v[0], v[1], v[2], v[3]};
    }
  }
  set_info(std::move(info));

  // Split folders, or scenarios directly under the root.
  std::vector<std::pair<std::string, fs::path>> split_dirs;  // (split name, folder)
  bool flat = false;
  for (const auto& name : rd::list_dirs(root_)) {
    const fs::path d = root_ / name;
    if (is_scenario_dir(d)) {
      flat = true;
      continue;
    }
    bool holds_scenarios = false;
    for (const auto& s : rd::list_dirs(d))
      if (is_scenario_dir(d / s)) {
        holds_scenarios = true;
        break;
      }
    if (holds_scenarios) split_dirs.emplace_back(split_of_folder(name), d);
  }
  // Frames in split order: train, val, test, then other folders by name.
  auto rank = [](const std::string& split) {
    return split == "train" ? 0 : split == "val" ? 1 : split == "test" ? 2 : 3;
  };
  std::stable_sort(split_dirs.begin(), split_dirs.end(),
                   [&](const auto& a, const auto& b) { return rank(a.first) < rank(b.first); });
  if (!split_dirs.empty() && flat)
    log().warn("{}: scenarios directly under the root are ignored (the root has split folders)", root_.string());

  std::map<std::string, std::vector<std::size_t>> splits;
  auto add_scenario = [&](const fs::path& dir, const std::string& split) {
    std::vector<int> ids;
    for (const auto& a : rd::list_dirs(dir))
      if (auto id = rd::parse_int(a); id && is_agent_dir(dir / a)) ids.push_back(static_cast<int>(*id));
    std::vector<int> vehicles, infra;
    for (int id : ids) (id >= 0 ? vehicles : infra).push_back(id);
    std::sort(vehicles.begin(), vehicles.end());
    std::sort(infra.begin(), infra.end(), std::greater<int>());  // -1, -2, ...
    if (vehicles.empty())
      throw DataError(dir.string(), "", "no vehicle agent (non-negative id) to be the learner");
    std::vector<int> order = vehicles;
    order.insert(order.end(), infra.begin(), infra.end());
    // Timestamps of each agent; a frame is a timestamp of the learner.
    std::vector<std::set<std::string>> stems(order.size());
    for (std::size_t k = 0; k < order.size(); ++k)
      for (const auto& f : rd::list_files(dir / std::to_string(order[k])))
        if (ends_with(f, ".yaml") && rd::parse_int(f.substr(0, f.size() - 5)))
          stems[k].insert(f.substr(0, f.size() - 5));
    std::vector<std::pair<int, std::string>> learner_stems;
    for (const auto& s : stems[0]) learner_stems.emplace_back(static_cast<int>(*rd::parse_int(s)), s);
    std::sort(learner_stems.begin(), learner_stems.end());
    for (const auto& [ts, stem] : learner_stems) {
      FrameRef ref;
      ref.scenario_dir = dir;
      ref.scenario = dir.filename().string();
      ref.stem = stem;
      ref.timestamp = ts;
      for (std::size_t k = 0; k < order.size(); ++k)
        if (stems[k].count(stem)) ref.agent_ids.push_back(order[k]);
      splits[split].push_back(frames_.size());
      frames_.push_back(std::move(ref));
    }
  };

  if (!split_dirs.empty()) {
    for (const auto& [split, d] : split_dirs)
      for (const auto& s : rd::list_dirs(d))
        if (is_scenario_dir(d / s)) add_scenario(d / s, split);
  } else {
    std::vector<std::string> scenarios;
    for (const auto& s : rd::list_dirs(root_))
      if (is_scenario_dir(root_ / s)) scenarios.push_back(s);
    const auto assign = core::split_of_sequences(scenarios.size());
    for (std::size_t i = 0; i < scenarios.size(); ++i) add_scenario(root_ / scenarios[i], assign[i]);
  }
  // Every standard split exists, possibly empty, and comes first; other folders follow by name.
  for (const char* s : {"train", "val", "test"}) {
    add_split(s, std::move(splits[s]));
    splits.erase(s);
  }
  for (auto& [name, idx] : splits) add_split(name, std::move(idx));
  log().debug("{}: OPV2V tree with {} frames", root_.string(), frames_.size());
}

core::Frame Opv2vDataset::frame(std::size_t i) const {
  if (i >= frames_.size())
    throw UsageError(fmt::format("{}: frame {} out of range ({} frames)", root_.string(), i, frames_.size()));
  const FrameRef& ref = frames_[i];
  core::Frame frame;
  frame.sequence = ref.scenario;
  frame.index = ref.timestamp;
  frame.timestamp_s = ref.timestamp * options_.tick_s;

  struct ObjectEntry {
    core::Object object;
  };
  std::map<int, ObjectEntry> objects;  // union over agents, first seen wins
  std::vector<int> object_order;
  std::vector<AgentFile> files;
  bool all_lde = true;
  std::optional<double> lde_timestamp;

  for (std::size_t k = 0; k < ref.agent_ids.size(); ++k) {
    const int folder = ref.agent_ids[k];
    const fs::path base = ref.scenario_dir / std::to_string(folder) / ref.stem;
    const Yaml y = rd::load_yaml(fs::path(base.string() + ".yaml"));
    if (!y.is_map()) y.fail("expected a map at the top level");
    AgentFile af;
    af.folder_id = folder;
    af.lde = y.find("lde");
    af.agent.id = agent_id_of_folder(folder, ref.scenario_dir / std::to_string(folder));
    af.agent.kind = folder < 0 ? core::AgentKind::infrastructure : core::AgentKind::vehicle;
    af.agent.lidar = options_.lidar;
    af.agent.T_world_from_sensor = pose_from_carla(y.at("lidar_pose").numbers(6));
    std::map<int, std::string> types;
    if (af.lde) {
      const Yaml& l = *af.lde;
      if (l.at("version").integer() != kLdeYamlVersion)
        l.at("version").fail(fmt::format("unsupported version (this build reads {})", kLdeYamlVersion));
      af.agent.id = static_cast<int>(l.at("agent_id").integer());
      try {
        af.agent.kind = core::agent_kind_from_string(l.at("kind").str());
      } catch (const DataError&) {
        throw;
      } catch (const Error& e) {
        l.at("kind").fail(e.what());
      }
      af.order = static_cast<int>(l.at("order").integer());
      af.agent.lidar = lidar_from_yaml(l.at("lidar"));
      lde_timestamp = l.at("timestamp_s").number();
      if (auto ob = l.find("own_box")) af.agent.box_world = box_from_carla(*ob);
      if (auto pts = l.find("points")) {
        af.has_points = true;
        for (const auto& [key, v] : pts->entries()) {
          auto id = rd::parse_int(key);
          if (!id) v.fail("object id is not an integer");
          const auto n = v.integer();
          if (n < 0 || n > std::numeric_limits<std::uint32_t>::max()) v.fail("point count out of range");
          af.points[static_cast<int>(*id)] = static_cast<std::uint32_t>(n);
        }
      }
      if (auto t = l.find("types"))
        for (const auto& [key, v] : t->entries()) {
          auto id = rd::parse_int(key);
          if (!id) v.fail("object id is not an integer");
          types[static_cast<int>(*id)] = v.str();
        }
    } else {
      all_lde = false;
    }
    auto add = [&](const std::string& key, const Yaml& e, std::optional<ClassType> ct) {
      auto id = rd::parse_int(key);
      if (!id) e.fail("object id is not an integer");
      auto box = box_from_carla(e);
      if (!box) {
        log().debug("{}: object {} has a zero extent, skipped", e.file(), key);
        return;
      }
      if (objects.count(static_cast<int>(*id))) return;
      ObjectEntry oe;
      oe.object.id = static_cast<int>(*id);
      oe.object.box_world = *box;
      if (!ct) {
        if (auto ot = e.find("obj_type")) ct = class_of_obj_type(*ot);
        else ct = ClassType{core::ObjectClass::vehicle, "car"};
      }
      oe.object.cls = ct->cls;
      oe.object.type = ct->type;
      if (auto t = types.find(oe.object.id); t != types.end()) oe.object.type = t->second;
      objects.emplace(oe.object.id, std::move(oe));
      object_order.push_back(static_cast<int>(*id));
    };
    for (const auto& [key, e] : y.at("vehicles").entries()) add(key, e, std::nullopt);
    if (af.lde)
      if (auto others = af.lde->find("objects"))
        for (const auto& [key, e] : others->entries()) {
          core::ObjectClass cls;
          try {
            cls = core::object_class_from_string(e.at("class").str());
          } catch (const DataError&) {
            throw;
          } catch (const Error& err) {
            e.at("class").fail(err.what());
          }
          add(key, e, ClassType{cls, e.at("type").str()});
        }
    PcdReadInfo pinfo;
    core::PointCloud cloud = read_pcd(fs::path(base.string() + ".pcd"), {}, &pinfo);
    for (std::size_t p = 0; p < cloud.size(); ++p) cloud.xyzi[4 * p + 1] = -cloud.xyzi[4 * p + 1];
    af.agent.cloud = std::move(cloud);
    files.push_back(std::move(af));
  }
  if (all_lde) {
    std::stable_sort(files.begin(), files.end(),
                     [](const AgentFile& a, const AgentFile& b) { return a.order < b.order; });
    if (lde_timestamp) frame.timestamp_s = *lde_timestamp;
  } else {
    // Real OPV2V: an agent's body appears in the other agents' `vehicles` under its folder id.
    for (auto& f : files) {
      auto it = objects.find(f.folder_id);
      if (it != objects.end()) f.agent.box_world = it->second.object.box_world;
    }
    const int learner = files.front().folder_id;
    if (objects.erase(learner))
      object_order.erase(std::remove(object_order.begin(), object_order.end(), learner), object_order.end());
  }
  for (auto& f : files) frame.agents.push_back(std::move(f.agent));
  for (int id : object_order) frame.objects.push_back(std::move(objects.at(id).object));
  if (options_.count_points) {
    for (auto& o : frame.objects) {
      o.points_per_agent.assign(frame.agents.size(), 0);
      for (std::size_t a = 0; a < frame.agents.size(); ++a) {
        auto it = files[a].points.find(o.id);
        o.points_per_agent[a] = files[a].has_points && it != files[a].points.end()
                                    ? it->second
                                    : count_points_in_box(frame.agents[a].cloud,
                                                          frame.agents[a].T_world_from_sensor, o.box_world);
      }
    }
  } else {
    for (auto& o : frame.objects) o.points_per_agent.assign(frame.agents.size(), 0);
  }
  return frame;
}

// ---------------------------------------------------------------------------------------------
// Export

namespace {

std::string flow(const std::vector<double>& v) {
  std::string s = "[";
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + rd::yaml_float(v[i]);
  return s + "]";
}

// The box as an OPV2V entry: location at the bottom centre (as CARLA's actor origin), center
// lifting it to the box centre, half sizes, angle [roll, yaw, pitch] in degrees, left-handed.
std::string box_entry(const core::Box3D& b, const std::string& indent) {
  std::string s;
  s += indent + "angle: " + flow({0.0, -b.yaw / kDeg, 0.0}) + "\n";
  s += indent + "center: " + flow({0.0, 0.0, 0.5 * b.h}) + "\n";
  s += indent + "extent: " + flow({0.5 * b.l, 0.5 * b.w, 0.5 * b.h}) + "\n";
  s += indent + "location: " + flow({b.x, -b.y, b.z - 0.5 * b.h}) + "\n";
  return s;
}

std::string quoted(const std::string& s) {
  std::string q = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') q += '\\';
    q += c;
  }
  return q + "\"";
}

std::string safe_name(const std::string& s, const char* what) {
  if (s.empty() || s == "." || s == "..") throw UsageError(fmt::format("cannot export an empty {} name", what));
  std::string out = s;
  for (char& c : out)
    if (c == '/' || c == '\\' || c == '\0') c = '_';
  return out;
}

std::vector<int> folder_ids(const core::Frame& f) {
  // OPV2V: vehicles have non-negative ids with the learner (ego) the smallest, infrastructure
  // negative ones. Keep the agents' ids where they already obey this, else number them (the
  // learner 0); the `lde` map keeps the real ids.
  const auto& A = f.agents;
  bool keep_vehicles = true, keep_infra = true;
  std::set<int> seen_v, seen_i;
  for (const auto& a : A) {
    if (a.kind == core::AgentKind::vehicle) {
      // OpenCOOD takes the first folder name in string order as the ego: the learner's id must
      // come first both numerically and as text ("12" < "3").
      if (a.id < 0 || a.id < A[0].id || !seen_v.insert(a.id).second ||
          (&a != &A[0] && std::to_string(a.id) < std::to_string(A[0].id)))
        keep_vehicles = false;
    } else if (a.id >= 0 || !seen_i.insert(a.id).second) {
      keep_infra = false;
    }
  }
  std::vector<int> ids(A.size());
  int next_vehicle = 0, next_infra = -1;
  for (std::size_t k = 0; k < A.size(); ++k) {
    if (A[k].kind == core::AgentKind::vehicle) ids[k] = keep_vehicles ? A[k].id : next_vehicle++;
    else ids[k] = keep_infra ? A[k].id : next_infra--;
  }
  return ids;
}

}  // namespace

void export_opv2v(const core::Dataset& dataset, const fs::path& dst, const Opv2vExportOptions& options) {
  std::error_code ec;
  if (fs::exists(dst, ec) && !options.overwrite)
    throw IoError(dst.string(), "already exists (use overwrite to replace it)");
  fs::path partial = dst;
  partial += ".partial";
  fs::remove_all(partial, ec);
  if (!fs::create_directories(partial, ec) && ec)
    throw IoError(partial.string(), "cannot create directory: " + ec.message());

  // Split folder of each frame (the first split that lists it).
  const std::size_t n = dataset.size();
  std::vector<std::string> folder(n);
  for (const auto& name : dataset.split_names())
    for (std::size_t i : dataset.split(name))
      if (i < n && folder[i].empty()) folder[i] = folder_of_split(name);
  std::size_t unsplit = 0;
  for (auto& f : folder)
    if (f.empty()) {
      f = "unsplit";
      ++unsplit;
    }
  if (unsplit) log().warn("export: {} frames belong to no split; written under unsplit/", unsplit);

  const core::DatasetInfo info = dataset.info();
  write_file_atomic(partial / "lde_dataset.yaml",
                    fmt::format("# Written by lde export --to opv2v\nname: {}\ndomain: {}\nbev_range: {}\n",
                                quoted(info.name), quoted(info.domain),
                                flow({info.bev_range.x_min, info.bev_range.x_max, info.bev_range.y_min,
                                      info.bev_range.y_max})));

  Progress progress("export opv2v", n, options.progress);
  for (std::size_t i = 0; i < n; ++i) {
    const core::Frame f = dataset.frame(i);
    if (f.agents.empty()) throw DataError(fmt::format("frame {}", i), "agents", "frame has no agents");
    if (f.agents[0].kind != core::AgentKind::vehicle)
      throw UsageError(fmt::format("frame {} ({}:{}): the learner is infrastructure; OPV2V's ego must be a vehicle",
                                   i, f.sequence, f.index));
    const auto ids = folder_ids(f);
    const fs::path scen = partial / folder[i] / safe_name(f.sequence, "sequence");
    const std::string stem = fmt::format("{:06d}", f.index);
    for (std::size_t k = 0; k < f.agents.size(); ++k) {
      const core::AgentFrame& a = f.agents[k];
      const fs::path dir = scen / std::to_string(ids[k]);
      fs::create_directories(dir, ec);
      if (ec) throw IoError(dir.string(), "cannot create directory: " + ec.message());
      core::PointCloud flipped = a.cloud;
      for (std::size_t p = 0; p < flipped.size(); ++p) flipped.xyzi[4 * p + 1] = -flipped.xyzi[4 * p + 1];
      write_file_atomic(dir / (stem + ".pcd"),
                        encode_pcd(flipped, {.encoding = PcdEncoding::binary, .rgb_intensity = true}),
                        /*fsync=*/false);

      std::string y = "# OPV2V metadata written by lde export (CARLA left-handed frame, degrees)\n";
      const auto pose = pose_to_carla(a.T_world_from_sensor);
      y += "lidar_pose: " + flow(pose) + "\n";
      if (a.box_world) {
        const core::Box3D& b = *a.box_world;
        y += "true_ego_pos: " + flow({b.x, -b.y, b.z - 0.5 * b.h, 0.0, -b.yaw / kDeg, 0.0}) + "\n";
      } else {
        y += "true_ego_pos: " + flow(pose) + "\n";
      }
      std::string vehicles, others, points, types;
      for (const auto& o : f.objects) {
        const std::string id = std::to_string(o.id);
        if (o.cls == core::ObjectClass::vehicle) {
          vehicles += "  " + id + ":\n" + box_entry(o.box_world, "    ");
          types += "    " + id + ": " + quoted(o.type) + "\n";
        } else {
          others += "    " + id + ":\n      class: " + std::string(core::to_string(o.cls)) +
                    "\n      type: " + quoted(o.type) + "\n" + box_entry(o.box_world, "      ");
        }
        if (k < o.points_per_agent.size())
          points += "    " + id + ": " + std::to_string(o.points_per_agent[k]) + "\n";
      }
      y += vehicles.empty() ? "vehicles: {}\n" : "vehicles:\n" + vehicles;
      y += "lde:\n";
      y += fmt::format("  version: {}\n  agent_id: {}\n  kind: {}\n  order: {}\n  timestamp_s: {}\n",
                       kLdeYamlVersion, a.id, core::to_string(a.kind), k, rd::yaml_float(f.timestamp_s));
      y += "  lidar:\n    vertical_angles_deg: " + flow(a.lidar.vertical_angles_deg) + "\n";
      y += fmt::format("    azimuth_steps: {}\n    horizontal_fov_deg: {}\n    range_m: {}\n",
                       a.lidar.azimuth_steps, rd::yaml_float(a.lidar.horizontal_fov_deg),
                       rd::yaml_float(a.lidar.range_m));
      y += fmt::format("    mount_height_m: {}\n    range_noise_m: {}\n    dropout: {}\n",
                       rd::yaml_float(a.lidar.mount_height_m), rd::yaml_float(a.lidar.range_noise_m),
                       rd::yaml_float(a.lidar.dropout));
      if (a.box_world) y += "  own_box:\n" + box_entry(*a.box_world, "    ");
      y += points.empty() ? "  points: {}\n" : "  points:\n" + points;
      y += types.empty() ? "  types: {}\n" : "  types:\n" + types;
      y += others.empty() ? "  objects: {}\n" : "  objects:\n" + others;
      write_file_atomic(dir / (stem + ".yaml"), y, /*fsync=*/false);
    }
    progress.advance();
  }
  progress.finish();
  if (fs::exists(dst, ec)) fs::remove_all(dst, ec);
  fs::rename(partial, dst, ec);
  if (ec) throw IoError(dst.string(), "cannot rename the finished export into place: " + ec.message());
}

}  // namespace lde::io
