#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "lde/core/box.hpp"

namespace lde::core {

/// Contiguous N×4 float32 points [x, y, z, intensity] in the sensor frame (metres; intensity in
/// [0, 1]). `data()` can be wrapped as a torch tensor with from_blob without a copy.
struct PointCloud {
  std::vector<float> xyzi;  // size 4·N

  std::size_t size() const { return xyzi.size() / 4; }
  bool empty() const { return xyzi.empty(); }
  const float* data() const { return xyzi.data(); }
  float* data() { return xyzi.data(); }
  std::span<const float> span() const { return xyzi; }
  Eigen::Vector3f point(std::size_t i) const { return {xyzi[4 * i], xyzi[4 * i + 1], xyzi[4 * i + 2]}; }
  float intensity(std::size_t i) const { return xyzi[4 * i + 3]; }
  void push_back(float x, float y, float z, float intensity) {
    xyzi.insert(xyzi.end(), {x, y, z, intensity});
  }
  bool operator==(const PointCloud&) const = default;
};

/// A spinning (or fixed-sector) LiDAR.
struct LidarSpec {
  std::vector<double> vertical_angles_deg;  // one per beam, elevation, degrees (+ up)
  int azimuth_steps = 1024;                 // rays per beam over the horizontal FoV
  double horizontal_fov_deg = 360.0;        // centred on +x of the sensor
  double range_m = 120.0;                   // maximum range
  double mount_height_m = 1.9;              // sensor height above the ground
  double range_noise_m = 0.02;              // σ of Gaussian range noise
  double dropout = 0.02;                    // probability that a return is lost

  int beams() const { return static_cast<int>(vertical_angles_deg.size()); }
  /// `beams` angles evenly spaced from `top_deg` down to `bottom_deg`.
  static std::vector<double> uniform_angles(int beams, double top_deg, double bottom_deg);
  bool operator==(const LidarSpec&) const = default;
};

enum class AgentKind { vehicle, infrastructure };
std::string_view to_string(AgentKind kind);
/// Throws lde::Error for an unknown name.
AgentKind agent_kind_from_string(std::string_view name);

/// One agent's view at one instant.
struct AgentFrame {
  int id = 0;
  AgentKind kind = AgentKind::vehicle;
  Eigen::Isometry3d T_world_from_sensor = Eigen::Isometry3d::Identity();
  LidarSpec lidar;
  PointCloud cloud;               // sensor frame
  std::optional<Box3D> box_world;  // the agent's own body (CAVs; DOtA uses it)
};

/// Object classes of the scenes. v1 evaluates `vehicle` only (docs/architecture.md#conventions).
enum class ObjectClass { vehicle, pedestrian, cyclist };
std::string_view to_string(ObjectClass cls);
ObjectClass object_class_from_string(std::string_view name);

struct Object {
  int id = 0;
  ObjectClass cls = ObjectClass::vehicle;
  std::string type;  // finer type: car, van, truck, bus, suv, pedestrian, ...
  Box3D box_world;
  std::vector<std::uint32_t> points_per_agent;  // aligned with Frame::agents
};

/// A synchronised multi-agent sample. agents[0] is the learner.
struct Frame {
  std::string sequence;
  int index = 0;  // frame index within the sequence
  double timestamp_s = 0.0;
  std::vector<AgentFrame> agents;
  std::vector<Object> objects;

  const AgentFrame& learner() const { return agents.at(0); }
  /// Points the learner's own scan put on object `o` (0 when no count is recorded).
  std::uint32_t learner_points(const Object& o) const {
    return o.points_per_agent.empty() ? 0 : o.points_per_agent[0];
  }
};

/// BEV extent [x_min, x_max) × [y_min, y_max) in the learner's sensor frame, metres.
struct BevRange {
  double x_min = -51.2, x_max = 51.2;
  double y_min = -51.2, y_max = 51.2;
  bool contains(double x, double y) const { return x >= x_min && x < x_max && y >= y_min && y < y_max; }
  bool operator==(const BevRange&) const = default;
};

}  // namespace lde::core
