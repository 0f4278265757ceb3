#include "lde/io/native.hpp"

#include <fcntl.h>  // AT_FDCWD
#include <fmt/format.h>
#include <stdio.h>  // renameat2, RENAME_EXCHANGE (glibc >= 2.28)
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <map>
#include <set>

#include "json_fields.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::io {

namespace fs = std::filesystem;
using detail::JsonField;
using nlohmann::json;
using nlohmann::ordered_json;

namespace {

constexpr const char* kDatasetFormat = "lde-native";
constexpr const char* kFrameFormat = "lde-native-frame";
constexpr const char* kDatasetFile = "dataset.yaml";
constexpr const char* kFrameFile = "frame.json";
constexpr double kRotationTolerance = 1e-6;  // |RᵀR − I| allowed in a stored pose (float noise)

// ---------------------------------------------------------------------------------------------
// Names and paths

// Sequence names become directory names: keep them to a portable, unambiguous set.
bool safe_sequence_name(const std::string& s) {
  if (s.empty() || s.size() > 200 || s[0] == '.') return false;
  for (char c : s) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-' || c == '.' || c == '+';
    if (!ok) return false;
  }
  return true;
}

fs::path frame_subdir(const std::string& sequence, int index) {
  return fs::path("frames") / sequence / fmt::format("{:06d}", index);
}

std::string agent_file(int id) { return fmt::format("agent_{}.bin", id); }

// ---------------------------------------------------------------------------------------------
// Point files: float32 N×4, little-endian.

std::uint32_t byteswap32(std::uint32_t v) {
  return (v >> 24) | ((v >> 8) & 0xff00u) | ((v << 8) & 0xff0000u) | (v << 24);
}

std::string encode_points(const core::PointCloud& cloud) {
  std::string bytes(cloud.xyzi.size() * sizeof(float), '\0');
  if (!bytes.empty()) std::memcpy(bytes.data(), cloud.xyzi.data(), bytes.size());
  if constexpr (std::endian::native == std::endian::big) {
    for (std::size_t i = 0; i < cloud.xyzi.size(); ++i) {
      std::uint32_t u;
      std::memcpy(&u, bytes.data() + 4 * i, 4);
      u = byteswap32(u);
      std::memcpy(bytes.data() + 4 * i, &u, 4);
    }
  }
  return bytes;
}

core::PointCloud decode_points(const std::string& bytes, std::size_t expected_points,
                               const fs::path& file, const std::string& count_field) {
  if (bytes.size() != expected_points * 16) {
    throw DataError(file.string(), "",
                    fmt::format("expected {} points ({} bytes, from {}), file has {} bytes{}",
                                expected_points, expected_points * 16, count_field, bytes.size(),
                                bytes.size() < expected_points * 16 ? " (truncated)" : ""));
  }
  core::PointCloud cloud;
  cloud.xyzi.resize(expected_points * 4);
  if (!bytes.empty()) std::memcpy(cloud.xyzi.data(), bytes.data(), bytes.size());
  if constexpr (std::endian::native == std::endian::big) {
    for (auto& f : cloud.xyzi) {
      std::uint32_t u;
      std::memcpy(&u, &f, 4);
      u = byteswap32(u);
      std::memcpy(&f, &u, 4);
    }
  }
  for (std::size_t i = 0; i < cloud.xyzi.size(); ++i) {
    if (!std::isfinite(cloud.xyzi[i])) {
      throw DataError(file.string(), fmt::format("points[{}]", i / 4),
                      fmt::format("non-finite value in column {}", i % 4));
    }
  }
  return cloud;
}

// ---------------------------------------------------------------------------------------------
// frame.json writing

void check_finite(const std::string& where, const std::string& field,
                  std::initializer_list<double> vs) {
  for (double v : vs) {
    if (!std::isfinite(v)) throw DataError(where, field, "refusing to write a non-finite value");
  }
}

ordered_json box_to_json(const core::Box3D& b) {
  return ordered_json{{"x", b.x}, {"y", b.y}, {"z", b.z},    {"l", b.l},
                      {"w", b.w}, {"h", b.h}, {"yaw", b.yaw}};
}

ordered_json pose_to_json(const Eigen::Isometry3d& T) {
  ordered_json rows = ordered_json::array();
  for (int r = 0; r < 3; ++r) {
    ordered_json row = ordered_json::array();
    for (int c = 0; c < 4; ++c) row.push_back(T.matrix()(r, c));
    rows.push_back(std::move(row));
  }
  return rows;
}

ordered_json lidar_to_json(const core::LidarSpec& s) {
  return ordered_json{{"vertical_angles_deg", s.vertical_angles_deg},
                      {"azimuth_steps", s.azimuth_steps},
                      {"horizontal_fov_deg", s.horizontal_fov_deg},
                      {"range_m", s.range_m},
                      {"mount_height_m", s.mount_height_m},
                      {"range_noise_m", s.range_noise_m},
                      {"dropout", s.dropout}};
}

// ---------------------------------------------------------------------------------------------
// frame.json reading

core::Box3D box_from(const JsonField& f) {
  f.require_object();
  core::Box3D b;
  b.x = f.at("x").number();
  b.y = f.at("y").number();
  b.z = f.at("z").number();
  b.l = f.at("l").number_at_least(0);
  b.w = f.at("w").number_at_least(0);
  b.h = f.at("h").number_at_least(0);
  b.yaw = f.at("yaw").number();
  return b;
}

Eigen::Isometry3d pose_from(const JsonField& f) {
  if (f.array_size() != 3) f.fail("expected 3 rows [R | t] of 4 numbers");
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (std::size_t r = 0; r < 3; ++r) {
    const JsonField row = f[r];
    if (row.array_size() != 4) row.fail("expected 4 numbers");
    for (std::size_t c = 0; c < 4; ++c) m(r, c) = row[c].number();
  }
  const Eigen::Matrix3d R = m.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() >
          kRotationTolerance ||
      R.determinant() <= 0) {
    f.fail("the 3×3 block is not a rotation matrix");
  }
  Eigen::Isometry3d T;
  T.matrix() = m;
  return T;
}

core::LidarSpec lidar_from(const JsonField& f) {
  f.require_object();
  core::LidarSpec s;
  const JsonField angles = f.at("vertical_angles_deg");
  s.vertical_angles_deg.resize(angles.array_size());
  for (std::size_t i = 0; i < s.vertical_angles_deg.size(); ++i) {
    const double a = angles[i].number();
    if (a < -90 || a > 90) angles[i].fail("elevation must be in [-90, 90] degrees");
    s.vertical_angles_deg[i] = a;
  }
  s.azimuth_steps = static_cast<int>(f.at("azimuth_steps").integer(1, 1 << 24));
  s.horizontal_fov_deg = f.at("horizontal_fov_deg").number();
  if (!(s.horizontal_fov_deg > 0 && s.horizontal_fov_deg <= 360)) {
    f.at("horizontal_fov_deg").fail("must be in (0, 360]");
  }
  s.range_m = f.at("range_m").number();
  if (!(s.range_m > 0)) f.at("range_m").fail("must be > 0");
  s.mount_height_m = f.at("mount_height_m").number();
  s.range_noise_m = f.at("range_noise_m").number_at_least(0);
  s.dropout = f.at("dropout").number_at_least(0);
  if (s.dropout > 1) f.at("dropout").fail("must be in [0, 1]");
  return s;
}

// ---------------------------------------------------------------------------------------------
// dataset.yaml

[[noreturn]] void yaml_fail(const fs::path& file, const std::string& field, const YAML::Node& n,
                            const std::string& reason) {
  const auto mark = n.Mark();
  std::string where = reason;
  if (mark.line >= 0) where += fmt::format(" (line {})", mark.line + 1);
  throw DataError(file.string(), field, where);
}

YAML::Node yaml_at(const fs::path& file, const YAML::Node& parent, const std::string& parent_field,
                   const std::string& key) {
  const std::string field = parent_field.empty() ? key : parent_field + "." + key;
  if (!parent.IsMap()) yaml_fail(file, parent_field, parent, "expected a mapping");
  YAML::Node n = parent[key];
  if (!n.IsDefined() || n.IsNull()) yaml_fail(file, field, parent, "missing required field");
  return n;
}

template <class T>
T yaml_as(const fs::path& file, const YAML::Node& n, const std::string& field, const char* what) {
  if (!n.IsScalar()) yaml_fail(file, field, n, std::string("expected ") + what);
  try {
    return n.as<T>();
  } catch (const YAML::Exception&) {
    yaml_fail(file, field, n, std::string("expected ") + what + ", got '" + n.Scalar() + "'");
  }
}

double yaml_number(const fs::path& file, const YAML::Node& n, const std::string& field) {
  const double v = yaml_as<double>(file, n, field, "a number");
  if (!std::isfinite(v)) yaml_fail(file, field, n, "not a finite number");
  return v;
}

// The shortest decimal that reads back as the same double (fmt's default), e.g. -51.2.
std::string exact_decimal(double v) { return fmt::format("{}", v); }

void emit_bev_range(YAML::Emitter& out, const core::BevRange& r) {
  out << YAML::Key << "bev_range" << YAML::Value << YAML::Flow << YAML::BeginMap;
  out << YAML::Key << "x_min" << YAML::Value << exact_decimal(r.x_min) << YAML::Key << "x_max"
      << YAML::Value << exact_decimal(r.x_max) << YAML::Key << "y_min" << YAML::Value
      << exact_decimal(r.y_min) << YAML::Key << "y_max" << YAML::Value << exact_decimal(r.y_max)
      << YAML::EndMap;
}

}  // namespace

// =============================================================================================
// Writing

void write_native_frame(const core::Frame& frame, const fs::path& frame_dir) {
  const std::string where = frame_dir.string();
  if (!safe_sequence_name(frame.sequence)) {
    throw DataError(
        where, "sequence",
        "sequence name '" + frame.sequence +
            "' is not a portable directory name ([A-Za-z0-9_.+-], not starting with '.')");
  }
  if (frame.index < 0) throw DataError(where, "index", "frame index must be >= 0");
  if (frame.agents.empty()) throw DataError(where, "agents", "a frame needs at least the learner");
  check_finite(where, "timestamp_s", {frame.timestamp_s});

  ordered_json j;
  j["format"] = kFrameFormat;
  j["format_version"] = kNativeFormatVersion;
  j["sequence"] = frame.sequence;
  j["index"] = frame.index;
  j["timestamp_s"] = frame.timestamp_s;
  ordered_json agents = ordered_json::array();
  std::set<int> ids;
  std::vector<std::pair<fs::path, std::string>> point_files;
  for (std::size_t a = 0; a < frame.agents.size(); ++a) {
    const auto& ag = frame.agents[a];
    const std::string field = fmt::format("agents[{}]", a);
    if (!ids.insert(ag.id).second) throw DataError(where, field + ".id", "duplicate agent id");
    if (ag.id < 0) throw DataError(where, field + ".id", "agent id must be >= 0");
    if (ag.cloud.xyzi.size() % 4 != 0)
      throw DataError(where, field + ".cloud", "size not a multiple of 4");
    for (std::size_t i = 0; i < ag.cloud.xyzi.size(); ++i) {
      if (!std::isfinite(ag.cloud.xyzi[i])) {
        throw DataError(where, fmt::format("{}.cloud[{}]", field, i / 4), "non-finite point");
      }
    }
    const auto& m = ag.T_world_from_sensor.matrix();
    for (int r = 0; r < 3; ++r)
      check_finite(where, field + ".T_world_from_sensor", {m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
    ordered_json ja;
    ja["id"] = ag.id;
    ja["kind"] = std::string(core::to_string(ag.kind));
    ja["T_world_from_sensor"] = pose_to_json(ag.T_world_from_sensor);
    ja["lidar"] = lidar_to_json(ag.lidar);
    if (ag.box_world) {
      const auto& b = *ag.box_world;
      check_finite(where, field + ".box_world", {b.x, b.y, b.z, b.l, b.w, b.h, b.yaw});
      ja["box_world"] = box_to_json(b);
    }
    ja["points"] = ag.cloud.size();
    agents.push_back(std::move(ja));
    point_files.emplace_back(frame_dir / agent_file(ag.id), encode_points(ag.cloud));
  }
  j["agents"] = std::move(agents);
  ordered_json objects = ordered_json::array();
  for (std::size_t i = 0; i < frame.objects.size(); ++i) {
    const auto& o = frame.objects[i];
    const std::string field = fmt::format("objects[{}]", i);
    const auto& b = o.box_world;
    check_finite(where, field + ".box_world", {b.x, b.y, b.z, b.l, b.w, b.h, b.yaw});
    if (!o.points_per_agent.empty() && o.points_per_agent.size() != frame.agents.size()) {
      throw DataError(
          where, field + ".points_per_agent",
          fmt::format("{} counts for {} agents", o.points_per_agent.size(), frame.agents.size()));
    }
    ordered_json jo;
    jo["id"] = o.id;
    jo["class"] = std::string(core::to_string(o.cls));
    jo["type"] = o.type;
    jo["box_world"] = box_to_json(b);
    jo["points_per_agent"] = o.points_per_agent;
    objects.push_back(std::move(jo));
  }
  j["objects"] = std::move(objects);

  std::error_code ec;
  fs::create_directories(frame_dir, ec);
  if (ec) throw IoError(where, "cannot create directory: " + ec.message());
  // Point files first, frame.json last: a frame directory with a frame.json is complete.
  for (const auto& [path, bytes] : point_files) write_file_atomic(path, bytes, /*fsync=*/false);
  write_file_atomic(frame_dir / kFrameFile, detail::dump_rows(j, {"agents", "objects"}),
                    /*fsync=*/false);
}

void write_native_dataset(const core::Dataset& dataset, const fs::path& dir,
                          const NativeWriteOptions& options) {
  std::error_code ec;
  if (dir.empty()) throw IoError("", "empty output directory");
  const fs::path target = dir.has_filename() ? dir : dir.parent_path();
  if (fs::exists(target, ec) && !options.overwrite) {
    throw IoError(target.string(), "already exists (pass overwrite to replace it)");
  }
  fs::path partial = target;
  partial += ".partial";
  fs::remove_all(partial, ec);  // a stale one from an interrupted run
  if (ec) throw IoError(partial.string(), "cannot remove stale partial output: " + ec.message());
  fs::create_directories(partial, ec);
  if (ec) throw IoError(partial.string(), "cannot create directory: " + ec.message());

  try {
    const core::DatasetInfo info = dataset.info();
    const auto& r = info.bev_range;
    check_finite(info.name, "bev_range", {r.x_min, r.x_max, r.y_min, r.y_max});
    if (!(r.x_min < r.x_max && r.y_min < r.y_max))
      throw DataError(info.name, "bev_range", "empty range");
    const std::size_t n = dataset.size();
    std::vector<std::pair<std::string, int>> keys;
    keys.reserve(n);
    std::set<std::pair<std::string, int>> seen;
    {
      Progress progress("writing " + target.string(), n, options.progress);
      for (std::size_t i = 0; i < n; ++i) {
        const core::Frame f = dataset.frame(i);
        if (!seen.emplace(f.sequence, f.index).second) {
          throw DataError(info.name, fmt::format("frame {}", i),
                          fmt::format("duplicate frame ({}, {})", f.sequence, f.index));
        }
        write_native_frame(f, partial / frame_subdir(f.sequence, f.index));
        keys.emplace_back(f.sequence, f.index);
        progress.advance();
      }
    }

    std::map<std::string, std::string> attributes;
    if (const auto* native = dynamic_cast<const NativeDataset*>(&dataset))
      attributes = native->attributes();
    for (const auto& [k, v] : options.attributes) attributes[k] = v;

    YAML::Emitter out;
    out << YAML::BeginMap;
    out << YAML::Key << "format" << YAML::Value << kDatasetFormat;
    out << YAML::Key << "format_version" << YAML::Value << kNativeFormatVersion;
    out << YAML::Key << "name" << YAML::Value << YAML::DoubleQuoted << info.name;
    out << YAML::Key << "domain" << YAML::Value << YAML::DoubleQuoted << info.domain;
    emit_bev_range(out, info.bev_range);
    out << YAML::Key << "attributes" << YAML::Value << YAML::BeginMap;
    for (const auto& [k, v] : attributes)
      out << YAML::Key << k << YAML::Value << YAML::DoubleQuoted << v;
    out << YAML::EndMap;
    out << YAML::Key << "splits" << YAML::Value << YAML::BeginMap;
    for (const auto& name : dataset.split_names()) {
      const std::vector<std::size_t> idx = dataset.split(name);
      // A split that is a union of whole sequences is written as those sequences (the normal
      // case: 8:1:1 by sequence, docs/simulator.md); anything else as frame positions, so that any
      // split round-trips.
      std::vector<std::string> seqs;
      std::set<std::string> seq_set;
      for (std::size_t i : idx) {
        if (i >= n) throw DataError(info.name, "splits." + name, "frame index out of range");
        if (seq_set.insert(keys[i].first).second) seqs.push_back(keys[i].first);
      }
      std::vector<std::size_t> rebuilt;
      for (std::size_t i = 0; i < n; ++i)
        if (seq_set.contains(keys[i].first)) rebuilt.push_back(i);
      out << YAML::Key << name << YAML::Value << YAML::BeginMap;
      if (rebuilt == idx) {
        out << YAML::Key << "sequences" << YAML::Value << YAML::Flow << YAML::BeginSeq;
        for (const auto& s : seqs) out << YAML::DoubleQuoted << s;
        out << YAML::EndSeq;
      } else {
        out << YAML::Key << "frames" << YAML::Value << YAML::Flow << idx;
      }
      out << YAML::EndMap;
    }
    out << YAML::EndMap;
    out << YAML::Key << "frames" << YAML::Value << YAML::BeginSeq;
    for (const auto& [s, i] : keys) {
      out << YAML::Flow << YAML::BeginMap << YAML::Key << "sequence" << YAML::Value
          << YAML::DoubleQuoted << s << YAML::Key << "index" << YAML::Value << i << YAML::EndMap;
    }
    out << YAML::EndSeq << YAML::EndMap;
    if (!out.good())
      throw IoError((partial / kDatasetFile).string(), "YAML emitter: " + out.GetLastError());
    write_file_atomic(partial / kDatasetFile, std::string(out.c_str()) + "\n");

    // Publish: the directory appears complete or not at all. Over an existing dataset, swap the
    // two in one step where the kernel can (renameat2 RENAME_EXCHANGE, Linux >= 3.15): a kill -9
    // between two plain renames would leave no dataset at `target` (the old one moved aside).
    fs::path old;
    if (fs::exists(target, ec) &&
        ::renameat2(AT_FDCWD, partial.c_str(), AT_FDCWD, target.c_str(), RENAME_EXCHANGE) == 0) {
      fs::remove_all(partial, ec);  // now the previous dataset; a kill here leaves a stale .partial
      log().info("wrote {} frames to {}", n, target.string());
      return;
    }
    if (fs::exists(target, ec)) {
      old = target;
      old += fmt::format(".old.{}", ::getpid());
      fs::remove_all(old, ec);
      fs::rename(target, old, ec);
      if (ec)
        throw IoError(target.string(), "cannot move the existing dataset aside: " + ec.message());
    }
    fs::rename(partial, target, ec);
    if (ec) {
      std::error_code ec2;
      if (!old.empty()) fs::rename(old, target, ec2);
      throw IoError(target.string(),
                    "cannot rename the finished dataset into place: " + ec.message());
    }
    if (!old.empty()) fs::remove_all(old, ec);
    log().debug("wrote {} frames to {}", n, target.string());  // the caller's closing line says it
  } catch (...) {
    std::error_code ec2;
    fs::remove_all(partial, ec2);
    throw;
  }
}

// =============================================================================================
// Reading

core::Frame read_native_frame(const fs::path& frame_dir) {
  const fs::path json_path = frame_dir / kFrameFile;
  const std::string file = json_path.string();
  const std::string text = read_file(json_path);
  const json doc = detail::parse_json(text, file);
  const JsonField top(doc, file, "");
  top.require_object();
  if (top.at("format").str() != kFrameFormat) {
    top.at("format").fail(fmt::format("expected \"{}\"", kFrameFormat));
  }
  const auto version = top.at("format_version").integer();
  if (version != kNativeFormatVersion) {
    top.at("format_version")
        .fail(fmt::format("unsupported version {} (this build reads {})", version,
                          kNativeFormatVersion));
  }
  core::Frame f;
  f.sequence = top.at("sequence").str();
  f.index = static_cast<int>(top.at("index").integer(0, std::numeric_limits<int>::max()));
  f.timestamp_s = top.at("timestamp_s").number();

  const JsonField agents = top.at("agents");
  const std::size_t n_agents = agents.array_size();
  if (n_agents == 0) agents.fail("a frame needs at least the learner");
  std::set<int> ids;
  for (std::size_t a = 0; a < n_agents; ++a) {
    const JsonField ja = agents[a];
    ja.require_object();
    core::AgentFrame ag;
    ag.id = static_cast<int>(ja.at("id").integer(0, std::numeric_limits<int>::max()));
    if (!ids.insert(ag.id).second) ja.at("id").fail("duplicate agent id");
    try {
      ag.kind = core::agent_kind_from_string(ja.at("kind").str());
    } catch (const DataError&) {
      throw;
    } catch (const Error& e) {
      ja.at("kind").fail(e.what());
    }
    ag.T_world_from_sensor = pose_from(ja.at("T_world_from_sensor"));
    ag.lidar = lidar_from(ja.at("lidar"));
    if (auto b = ja.find("box_world")) ag.box_world = box_from(*b);
    const auto n_points =
        static_cast<std::size_t>(ja.at("points").integer(0, std::int64_t{1} << 34));
    const fs::path bin = frame_dir / agent_file(ag.id);
    ag.cloud = decode_points(read_file(bin), n_points, bin, file + ": " + ja.path() + ".points");
    f.agents.push_back(std::move(ag));
  }

  const JsonField objects = top.at("objects");
  const std::size_t n_objects = objects.array_size();
  f.objects.reserve(n_objects);
  for (std::size_t i = 0; i < n_objects; ++i) {
    const JsonField jo = objects[i];
    jo.require_object();
    core::Object o;
    o.id = static_cast<int>(
        jo.at("id").integer(std::numeric_limits<int>::min(), std::numeric_limits<int>::max()));
    try {
      o.cls = core::object_class_from_string(jo.at("class").str());
    } catch (const DataError&) {
      throw;
    } catch (const Error& e) {
      jo.at("class").fail(e.what());
    }
    o.type = jo.at("type").str();
    o.box_world = box_from(jo.at("box_world"));
    const JsonField counts = jo.at("points_per_agent");
    const std::size_t nc = counts.array_size();
    if (nc != 0 && nc != n_agents) {
      counts.fail(
          fmt::format("{} counts for {} agents (expected one per agent, or none)", nc, n_agents));
    }
    o.points_per_agent.resize(nc);
    for (std::size_t k = 0; k < nc; ++k)
      o.points_per_agent[k] = static_cast<std::uint32_t>(counts[k].integer(0, 0xffffffffLL));
    f.objects.push_back(std::move(o));
  }
  return f;
}

NativeDataset::NativeDataset(fs::path dir)
    : core::IndexedDataset(dir.string()), dir_(std::move(dir)) {
  try {
    load_index();
  } catch (const YAML::Exception& e) {
    // Anything the field checks below did not anticipate (a non-scalar key, ...).
    throw DataError((dir_ / kDatasetFile).string(), "", std::string("malformed YAML: ") + e.what());
  }
}

void NativeDataset::load_index() {
  const fs::path yaml_path = dir_ / kDatasetFile;
  const std::string file = yaml_path.string();
  std::error_code ec;
  if (!fs::is_directory(dir_, ec)) throw IoError(dir_.string(), "not a directory");
  const std::string text = read_file(yaml_path);
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw DataError(file, "", std::string("malformed YAML: ") + e.what());
  }
  if (!root.IsMap()) throw DataError(file, "", "expected a YAML mapping at the top");
  const auto format =
      yaml_as<std::string>(yaml_path, yaml_at(yaml_path, root, "", "format"), "format", "a string");
  if (format != kDatasetFormat) {
    throw DataError(file, "format",
                    fmt::format("expected \"{}\", got \"{}\"", kDatasetFormat, format));
  }
  const int version = yaml_as<int>(yaml_path, yaml_at(yaml_path, root, "", "format_version"),
                                   "format_version", "an integer");
  if (version != kNativeFormatVersion) {
    throw DataError(
        file, "format_version",
        fmt::format("unsupported version {} (this build reads {})", version, kNativeFormatVersion));
  }
  core::DatasetInfo info;
  info.name =
      yaml_as<std::string>(yaml_path, yaml_at(yaml_path, root, "", "name"), "name", "a string");
  info.domain =
      yaml_as<std::string>(yaml_path, yaml_at(yaml_path, root, "", "domain"), "domain", "a string");
  const YAML::Node range = yaml_at(yaml_path, root, "", "bev_range");
  info.bev_range.x_min =
      yaml_number(yaml_path, yaml_at(yaml_path, range, "bev_range", "x_min"), "bev_range.x_min");
  info.bev_range.x_max =
      yaml_number(yaml_path, yaml_at(yaml_path, range, "bev_range", "x_max"), "bev_range.x_max");
  info.bev_range.y_min =
      yaml_number(yaml_path, yaml_at(yaml_path, range, "bev_range", "y_min"), "bev_range.y_min");
  info.bev_range.y_max =
      yaml_number(yaml_path, yaml_at(yaml_path, range, "bev_range", "y_max"), "bev_range.y_max");
  if (!(info.bev_range.x_min < info.bev_range.x_max) ||
      !(info.bev_range.y_min < info.bev_range.y_max)) {
    throw DataError(file, "bev_range", "empty range (need x_min < x_max, y_min < y_max)");
  }
  set_info(std::move(info));

  if (const YAML::Node attrs = root["attributes"]; attrs.IsDefined() && !attrs.IsNull()) {
    if (!attrs.IsMap()) yaml_fail(yaml_path, "attributes", attrs, "expected a mapping");
    for (const auto& kv : attrs) {
      const auto key = kv.first.as<std::string>();
      attributes_[key] =
          yaml_as<std::string>(yaml_path, kv.second, "attributes." + key, "a scalar");
    }
  }

  const YAML::Node frames = yaml_at(yaml_path, root, "", "frames");
  if (!frames.IsSequence()) yaml_fail(yaml_path, "frames", frames, "expected a list");
  std::set<std::pair<std::string, int>> seen;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::string field = fmt::format("frames[{}]", i);
    const YAML::Node fr = frames[i];
    auto seq = yaml_as<std::string>(yaml_path, yaml_at(yaml_path, fr, field, "sequence"),
                                    field + ".sequence", "a string");
    if (!safe_sequence_name(seq))
      yaml_fail(yaml_path, field + ".sequence", fr, "not a valid sequence name");
    const int index = yaml_as<int>(yaml_path, yaml_at(yaml_path, fr, field, "index"),
                                   field + ".index", "an integer");
    if (index < 0) yaml_fail(yaml_path, field + ".index", fr, "must be >= 0");
    if (!seen.emplace(seq, index).second) yaml_fail(yaml_path, field, fr, "duplicate frame");
    frames_.emplace_back(std::move(seq), index);
  }

  const YAML::Node splits = yaml_at(yaml_path, root, "", "splits");
  if (!splits.IsMap()) yaml_fail(yaml_path, "splits", splits, "expected a mapping");
  for (const auto& kv : splits) {
    const auto name = kv.first.as<std::string>();
    const std::string field = "splits." + name;
    if (name.empty() || name == "all" || name == "adaptation") {
      yaml_fail(yaml_path, field, kv.first, "reserved or empty split name");
    }
    const YAML::Node s = kv.second;
    if (!s.IsMap())
      yaml_fail(yaml_path, field, s, "expected {sequences: [...]} or {frames: [...]}");
    std::vector<std::size_t> idx;
    if (const YAML::Node seqs = s["sequences"]; seqs.IsDefined()) {
      if (!seqs.IsSequence()) yaml_fail(yaml_path, field + ".sequences", seqs, "expected a list");
      std::set<std::string> wanted;
      for (std::size_t k = 0; k < seqs.size(); ++k) {
        const auto seq = yaml_as<std::string>(
            yaml_path, seqs[k], fmt::format("{}.sequences[{}]", field, k), "a string");
        const bool known = std::any_of(frames_.begin(), frames_.end(),
                                       [&](const auto& f) { return f.first == seq; });
        if (!known)
          yaml_fail(yaml_path, fmt::format("{}.sequences[{}]", field, k), seqs[k],
                    "sequence '" + seq + "' has no frames");
        wanted.insert(seq);
      }
      for (std::size_t i = 0; i < frames_.size(); ++i)
        if (wanted.contains(frames_[i].first)) idx.push_back(i);
    } else if (const YAML::Node pos = s["frames"]; pos.IsDefined()) {
      if (!pos.IsSequence()) yaml_fail(yaml_path, field + ".frames", pos, "expected a list");
      for (std::size_t k = 0; k < pos.size(); ++k) {
        const auto p = yaml_as<long long>(yaml_path, pos[k], fmt::format("{}.frames[{}]", field, k),
                                          "an integer");
        if (p < 0 || static_cast<std::size_t>(p) >= frames_.size()) {
          yaml_fail(yaml_path, fmt::format("{}.frames[{}]", field, k), pos[k],
                    "frame position out of range");
        }
        idx.push_back(static_cast<std::size_t>(p));
      }
    } else {
      yaml_fail(yaml_path, field, s, "expected {sequences: [...]} or {frames: [...]}");
    }
    add_split(name, std::move(idx));
  }
}

std::size_t NativeDataset::size() const { return frames_.size(); }

std::string NativeDataset::unknown_split_message(const std::string& name) const {
  return fmt::format("{}: no split '{}' (has: {}; also 'all')", dir_.string(), name, split_list());
}

core::Frame NativeDataset::frame(std::size_t i) const {
  if (i >= frames_.size()) {
    throw Error(
        fmt::format("{}: frame {} out of range (size {})", dir_.string(), i, frames_.size()));
  }
  const auto& [seq, index] = frames_[i];
  const fs::path frame_dir = dir_ / frame_subdir(seq, index);
  core::Frame f = read_native_frame(frame_dir);
  if (f.sequence != seq || f.index != index) {
    throw DataError((frame_dir / kFrameFile).string(), "sequence",
                    fmt::format("frame.json says ({}, {}) but dataset.yaml lists ({}, {}) here",
                                f.sequence, f.index, seq, index));
  }
  return f;
}

}  // namespace lde::io
