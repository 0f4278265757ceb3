#include "lde/io/dair.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <unordered_map>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/object_points.hpp"
#include "lde/io/pcd.hpp"
#include "reader_util.hpp"

namespace lde::io {

namespace fs = std::filesystem;
using rd::Json;

namespace {

std::string basename_of(const std::string& p) { return fs::path(p).filename().string(); }

// "batch_id" and timestamps come as strings or numbers depending on the release.
std::string scalar_text(const Json& j) {
  if (j.raw().is_string()) return j.raw().get<std::string>();
  if (j.raw().is_number_integer()) return std::to_string(j.raw().get<std::int64_t>());
  if (j.raw().is_number()) return fmt::format("{}", j.raw().get<double>());
  j.fail("expected a string or a number");
}

struct ClassType {
  core::ObjectClass cls;
  std::string type;
};

// nullopt: a class we do not model (traffic cones).
std::optional<ClassType> class_of(const Json& j) {
  std::string t = j.str();
  std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return std::tolower(c); });
  if (t == "car" || t == "van" || t == "truck" || t == "bus") return ClassType{core::ObjectClass::vehicle, t};
  if (t == "pedestrian" || t == "barrowlist") return ClassType{core::ObjectClass::pedestrian, t};
  if (t == "cyclist" || t == "motorcyclist" || t == "tricyclist") return ClassType{core::ObjectClass::cyclist, t};
  if (t == "trafficcone") return std::nullopt;
  j.fail(fmt::format("unknown DAIR-V2X object type '{}'", j.str()));
}

// A calibration file: {rotation, translation} or {transform: {rotation, translation}}, with an
// optional relative_error {delta_x, delta_y} (infrastructure side).
struct Calib {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  std::optional<Eigen::Vector2d> relative_error;
};

Calib read_calib(const fs::path& path) {
  const nlohmann::json doc = rd::load_json(path);
  const Json root(doc, path.string(), "");
  const Json body = root.find("transform") ? root.at("transform") : root;
  Calib c;
  c.T = rd::make_isometry(body.at("rotation").rotation3(), body.at("translation").vec3());
  if (auto re = root.find("relative_error"))
    c.relative_error = Eigen::Vector2d(re->at("delta_x").number_or_numeric_string(),
                                       re->at("delta_y").number_or_numeric_string());
  return c;
}

// A file named by a data_info.json entry. That it is missing is the entry's fault, so the error
// names the entry and its key (read_file would name only the path it was given).
const fs::path& listed(const fs::path& path, const std::string& entry, const char* key) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec))
    throw DataError(entry, key,
                    fmt::format("'{}': {}", path.string(),
                                fs::exists(path, ec) ? "not a regular file" : "no such file"));
  return path;
}

// A box from the 8 world points (devkit order), checked to be a box.
core::Box3D box_from_corners(const Json& pts) {
  if (pts.size() != 8) pts.fail(fmt::format("expected 8 corners, got {}", pts.size()));
  std::array<Eigen::Vector3d, 8> c;
  for (std::size_t i = 0; i < 8; ++i) c[i] = pts[i].vec3();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const auto& p : c) centre += p / 8.0;
  const Eigen::Vector3d front = (c[0] + c[1] + c[4] + c[5]) / 4, back = (c[2] + c[3] + c[6] + c[7]) / 4;
  const Eigen::Vector3d left = (c[0] + c[3] + c[4] + c[7]) / 4, right = (c[1] + c[2] + c[5] + c[6]) / 4;
  core::Box3D b;
  b.x = centre.x();
  b.y = centre.y();
  b.z = centre.z();
  b.l = (front - back).head<2>().norm();
  b.w = (left - right).head<2>().norm();
  b.h = ((c[4] + c[5] + c[6] + c[7]) / 4 - (c[0] + c[1] + c[2] + c[3]) / 4).z();
  b.yaw = std::atan2(front.y() - back.y(), front.x() - back.x());
  // Finite corners can still overflow (|x| near 1e308): the corner check below would compare NaNs.
  for (double v : {b.x, b.y, b.z, b.l, b.w, b.h, b.yaw})
    if (!std::isfinite(v)) pts.fail("the corners are too large to make a finite box");
  if (!(b.h > 0)) pts.fail("top corners (4–7) are not above the bottom ones (0–3)");
  // Our corner i is theirs: 0 → 0 (+l,+w), 1 → 3 (−l,+w), 2 → 2 (−l,−w), 3 → 1 (+l,−w), top alike.
  const auto mine = b.corners();
  constexpr int kTheirs[8] = {0, 3, 2, 1, 4, 7, 6, 5};
  double err = 0;
  for (int i = 0; i < 8; ++i) err = std::max(err, (mine[i] - c[kTheirs[i]]).norm());
  // Boxes labelled in a LiDAR frame tilted against the world may lean a few centimetres.
  constexpr double kTolerance_m = 0.2;
  if (err > kTolerance_m)
    pts.fail(fmt::format("the 8 points are not a box in the devkit's corner order (off by {:.3f} m)", err));
  return b.normalized();
}

// A single-side label (LiDAR frame) → world.
core::Box3D box_from_side_label(const Json& e, const Eigen::Isometry3d& T_world_from_lidar) {
  const Json dim = e.at("3d_dimensions");
  const Json loc = e.at("3d_location");
  core::Box3D b;
  b.h = dim.at("h").number_or_numeric_string();
  b.w = dim.at("w").number_or_numeric_string();
  b.l = dim.at("l").number_or_numeric_string();
  b.x = loc.at("x").number_or_numeric_string();
  b.y = loc.at("y").number_or_numeric_string();
  b.z = loc.at("z").number_or_numeric_string();
  b.yaw = e.at("rotation").number_or_numeric_string();
  if (b.l < 0 || b.w < 0 || b.h < 0) dim.fail("negative size");
  return b.transformed(T_world_from_lidar).normalized();
}

}  // namespace

core::LidarSpec dair_vehicle_lidar() {
  core::LidarSpec s;
  s.vertical_angles_deg = core::LidarSpec::uniform_angles(40, 15.0, -25.0);
  s.azimuth_steps = 1024;
  s.horizontal_fov_deg = 360.0;
  s.range_m = 100.0;
  s.mount_height_m = 1.9;
  s.range_noise_m = 0.0;
  s.dropout = 0.0;
  return s;
}

core::LidarSpec dair_infrastructure_lidar() {
  core::LidarSpec s;
  s.vertical_angles_deg = core::LidarSpec::uniform_angles(128, 0.0, -40.0);
  s.azimuth_steps = 1024;
  s.horizontal_fov_deg = 120.0;
  s.range_m = 150.0;
  s.mount_height_m = 6.0;
  s.range_noise_m = 0.0;
  s.dropout = 0.0;
  return s;
}

bool is_dair_root(const fs::path& root) {
  std::error_code ec;
  return fs::is_regular_file(root / "cooperative" / "data_info.json", ec) &&
         fs::is_regular_file(root / "vehicle-side" / "data_info.json", ec) &&
         fs::is_regular_file(root / "infrastructure-side" / "data_info.json", ec);
}

DairDataset::DairDataset(fs::path root, DairOptions options)
    : core::IndexedDataset(root.string()), root_(std::move(root)), options_(std::move(options)) {
  if (!is_dair_root(root_))
    throw UsageError(fmt::format(
        "{}: not a DAIR-V2X-C root (cooperative/, vehicle-side/, infrastructure-side/ data_info.json)",
        root_.string()));
  set_info({root_.string(), "dair", options_.bev_range});
  const fs::path coop_path = root_ / "cooperative" / "data_info.json";
  const fs::path veh_path = root_ / "vehicle-side" / "data_info.json";
  const fs::path inf_path = root_ / "infrastructure-side" / "data_info.json";
  const nlohmann::json coop_doc = rd::load_json(coop_path), veh_doc = rd::load_json(veh_path),
                       inf_doc = rd::load_json(inf_path);
  const Json coop(coop_doc, coop_path.string(), ""), veh(veh_doc, veh_path.string(), ""),
      inf(inf_doc, inf_path.string(), "");
  auto index = [](const Json& list) {
    std::unordered_map<std::string, std::size_t> by_name;
    for (std::size_t k = 0, n = list.size(); k < n; ++k) {
      const std::string name = basename_of(list[k].at("pointcloud_path").str());
      if (!by_name.emplace(name, k).second)
        list[k].at("pointcloud_path").fail(fmt::format("point cloud '{}' listed twice", name));
    }
    return by_name;
  };
  const auto veh_by_name = index(veh), inf_by_name = index(inf);

  const bool need_coop = options_.labels == DairLabelSource::cooperative;
  const bool need_veh = options_.labels == DairLabelSource::vehicle;
  const bool need_inf = options_.labels == DairLabelSource::infrastructure;
  for (std::size_t k = 0, n = coop.size(); k < n; ++k) {
    const Json e = coop[k];
    FrameRef f;
    f.entry = fmt::format("{}[{}]", coop_path.string(), k);
    const Json vpc = e.at("vehicle_pointcloud_path"), ipc = e.at("infrastructure_pointcloud_path");
    f.vehicle_pcd = root_ / vpc.str();
    f.infra_pcd = root_ / ipc.str();
    if (need_coop) f.coop_label = root_ / e.at("cooperative_label_path").str();
    if (auto off = e.find("system_error_offset")) {
      f.has_offset = true;
      f.delta_x = off->at("delta_x").number_or_numeric_string();
      f.delta_y = off->at("delta_y").number_or_numeric_string();
    }
    auto vit = veh_by_name.find(basename_of(vpc.str()));
    if (vit == veh_by_name.end())
      vpc.fail(fmt::format("no entry for '{}' in {}", basename_of(vpc.str()), veh_path.string()));
    auto iit = inf_by_name.find(basename_of(ipc.str()));
    if (iit == inf_by_name.end())
      ipc.fail(fmt::format("no entry for '{}' in {}", basename_of(ipc.str()), inf_path.string()));
    const Json v = veh[vit->second], i = inf[iit->second];
    f.vehicle_entry = fmt::format("{}[{}]", veh_path.string(), vit->second);
    f.infra_entry = fmt::format("{}[{}]", inf_path.string(), iit->second);
    const fs::path vside = root_ / "vehicle-side", iside = root_ / "infrastructure-side";
    f.lidar_to_novatel = vside / v.at("calib_lidar_to_novatel_path").str();
    f.novatel_to_world = vside / v.at("calib_novatel_to_world_path").str();
    f.virtuallidar_to_world = iside / i.at("calib_virtuallidar_to_world_path").str();
    if (need_veh) f.vehicle_label = vside / v.at("label_lidar_path").str();
    if (need_inf) f.infra_label = iside / i.at("label_lidar_path").str();
    f.sequence = scalar_text(v.at("batch_id"));
    const std::string stem = fs::path(vpc.str()).stem().string();
    auto id = rd::parse_int(stem);
    if (!id) vpc.fail(fmt::format("point cloud name '{}' is not a frame number", stem));
    f.index = static_cast<int>(*id);
    const Json ts = v.at("pointcloud_timestamp");
    f.timestamp_s = ts.number_or_numeric_string() * 1e-6;  // microseconds
    frames_.push_back(std::move(f));
  }
  // Sequences in batch order (numerically where the ids are numbers), frames by id.
  auto seq_key = [](const std::string& s) {
    auto v = rd::parse_int(s);
    return std::make_pair(v ? *v : std::numeric_limits<std::int64_t>::max(), s);
  };
  std::stable_sort(frames_.begin(), frames_.end(), [&](const FrameRef& a, const FrameRef& b) {
    if (a.sequence != b.sequence) return seq_key(a.sequence) < seq_key(b.sequence);
    return a.index < b.index;
  });

  std::map<std::string, std::vector<std::size_t>> splits;
  fs::path split_file = options_.split_file;
  if (split_file.empty() && fs::exists(root_ / "cooperative-split-data.json"))
    split_file = root_ / "cooperative-split-data.json";
  if (!split_file.empty()) {
    const nlohmann::json doc = rd::load_json(split_file);
    const Json top(doc, split_file.string(), "");
    const Json sp = top.find("cooperative_split") ? top.at("cooperative_split") : top;
    std::unordered_map<int, std::string> split_of;
    for (const char* s : {"train", "val", "test"}) {
      const Json list = sp.at(s);
      for (std::size_t k = 0, n = list.size(); k < n; ++k) {
        const auto id = list[k].integer();
        split_of[static_cast<int>(id)] = s;
      }
    }
    std::size_t unlisted = 0;
    for (std::size_t k = 0; k < frames_.size(); ++k) {
      auto it = split_of.find(frames_[k].index);
      if (it == split_of.end()) ++unlisted;
      else
        splits[it->second].push_back(k);
    }
    if (unlisted) log().info("{}: {} frames are in no split of {}", root_.string(), unlisted, split_file.string());
  } else {
    std::vector<std::string> seqs;
    for (const auto& f : frames_)
      if (seqs.empty() || seqs.back() != f.sequence) seqs.push_back(f.sequence);
    const auto assign = core::split_of_sequences(seqs.size());
    std::map<std::string, std::string> split_of;
    for (std::size_t s = 0; s < seqs.size(); ++s) split_of[seqs[s]] = assign[s];
    for (std::size_t k = 0; k < frames_.size(); ++k)
      splits[split_of[frames_[k].sequence]].push_back(k);
  }
  for (const char* s : {"train", "val", "test"}) add_split(s, std::move(splits[s]));
}

core::Frame DairDataset::frame(std::size_t i) const {
  if (i >= frames_.size())
    throw UsageError(fmt::format("{}: frame {} out of range ({} frames)", root_.string(), i, frames_.size()));
  const FrameRef& ref = frames_[i];
  core::Frame frame;
  frame.sequence = ref.sequence;
  frame.index = ref.index;
  frame.timestamp_s = ref.timestamp_s;

  core::AgentFrame veh;
  veh.id = 0;
  veh.kind = core::AgentKind::vehicle;
  veh.lidar = options_.vehicle_lidar;
  veh.T_world_from_sensor =
      read_calib(listed(ref.novatel_to_world, ref.vehicle_entry, "calib_novatel_to_world_path")).T *
      read_calib(listed(ref.lidar_to_novatel, ref.vehicle_entry, "calib_lidar_to_novatel_path")).T;
  veh.cloud = read_pcd(listed(ref.vehicle_pcd, ref.entry, "vehicle_pointcloud_path"),
                       {.intensity_scale = options_.intensity_scale});

  core::AgentFrame inf;
  inf.id = 1;
  inf.kind = core::AgentKind::infrastructure;
  inf.lidar = options_.infrastructure_lidar;
  const Calib inf_calib =
      read_calib(listed(ref.virtuallidar_to_world, ref.infra_entry, "calib_virtuallidar_to_world_path"));
  inf.T_world_from_sensor = inf_calib.T;
  double dx = ref.delta_x, dy = ref.delta_y;
  if (!ref.has_offset) {
    if (!inf_calib.relative_error)
      throw DataError(ref.entry, "system_error_offset",
                      fmt::format("missing, and {} has no relative_error either", ref.virtuallidar_to_world.string()));
    dx = inf_calib.relative_error->x();
    dy = inf_calib.relative_error->y();
  }
  inf.T_world_from_sensor.translation() += Eigen::Vector3d(dx, dy, 0.0);
  inf.cloud = read_pcd(listed(ref.infra_pcd, ref.entry, "infrastructure_pointcloud_path"),
                       {.intensity_scale = options_.intensity_scale});

  const fs::path& label_path =
      options_.labels == DairLabelSource::cooperative
          ? listed(ref.coop_label, ref.entry, "cooperative_label_path")
      : options_.labels == DairLabelSource::vehicle
          ? listed(ref.vehicle_label, ref.vehicle_entry, "label_lidar_path")
          : listed(ref.infra_label, ref.infra_entry, "label_lidar_path");
  const nlohmann::json doc = rd::load_json(label_path);
  const Json labels(doc, label_path.string(), "");
  for (std::size_t k = 0, n = labels.size(); k < n; ++k) {
    const Json e = labels[k];
    auto ct = class_of(e.at("type"));
    if (!ct) continue;
    core::Box3D box;
    if (options_.labels == DairLabelSource::cooperative) {
      box = box_from_corners(e.at("world_8_points"));
    } else {
      box = box_from_side_label(e, options_.labels == DairLabelSource::vehicle ? veh.T_world_from_sensor
                                                                             : inf.T_world_from_sensor);
    }
    // The devkit drops labels with a zero size; so do we.
    if (box.l < 1e-3 || box.w < 1e-3 || box.h < 1e-3) {
      log().debug("{}[{}]: degenerate box skipped", label_path.string(), k);
      continue;
    }
    core::Object o;
    o.id = static_cast<int>(k);
    o.cls = ct->cls;
    o.type = ct->type;
    o.box_world = box;
    frame.objects.push_back(std::move(o));
  }
  frame.agents.push_back(std::move(veh));
  frame.agents.push_back(std::move(inf));
  if (options_.count_points) count_object_points(frame);
  else
    for (auto& o : frame.objects) o.points_per_agent.assign(frame.agents.size(), 0);
  return frame;
}

}  // namespace lde::io
