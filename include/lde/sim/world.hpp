#pragma once
// The procedural world of one sequence (docs/simulator.md#the-world): a town (road grid, sidewalks
// with curbs, buildings with gaps, trees, poles), actors (moving traffic on the green axis, queues
// at the red lights, parked cars, pedestrians on the sidewalks) with straight-lane motion, and the
// agents (CAVs within 70 m of the learner, a roadside unit for dair). Everything follows from
// (preset, seed, sequence).

#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"
#include "lde/sim/mesh.hpp"
#include "lde/sim/presets.hpp"

namespace lde::sim {

inline constexpr double kFrameRateHz = 10.0;  // frames within a sequence (docs/simulator.md)

/// An axis-aligned building footprint with its height (metres, world frame).
struct Building {
  double x0, x1, y0, y1, height_m;
};

/// Static layout, kept for pictures and tests.
struct Town {
  std::vector<double> road_x;  // centre lines of the roads along y (their x)
  std::vector<double> road_y;  // centre lines of the roads along x (their y)
  double road_width_m = 0;     // curb to curb
  double sidewalk_width_m = 0;
  double x_min = 0, x_max = 0, y_min = 0, y_max = 0;  // extent of the road grid
  std::vector<Building> buildings;
  std::vector<Eigen::Vector3d> trees;  // trunk base (x, y) and crown radius in z
  std::vector<Eigen::Vector2d> poles;
};

enum class Motion { moving, queued, parked, walking };

/// A vehicle or pedestrian. Its box moves in a straight line: centre(t) = start + velocity·t.
struct Actor {
  int id = 0;
  core::ObjectClass cls = core::ObjectClass::vehicle;
  std::string type;
  Motion motion = Motion::parked;
  double l = 0, w = 0, h = 0;  // tight box size
  double base_z = 0;           // ground level under it (sidewalks are raised)
  Eigen::Vector2d start{0, 0};
  Eigen::Vector2d velocity{0, 0};  // m/s
  double yaw = 0;
  std::shared_ptr<const TriangleMesh> mesh;  // vehicle frame, centred on the box

  core::Box3D box(double t) const;
  /// T_world_from_body (body origin = box centre).
  Eigen::Isometry3d pose(double t) const;
};

/// An agent: a CAV (an actor) or the roadside unit.
struct AgentSpec {
  core::AgentKind kind = core::AgentKind::vehicle;
  int actor = -1;  // index into SequenceWorld::actors (CAVs), -1 for the RSU
  Eigen::Isometry3d rsu_pose = Eigen::Isometry3d::Identity();  // T_world_from_sensor (RSU)
  core::LidarSpec lidar;
};

struct SequenceWorld {
  std::string name;  // "seq0007"
  int index = 0;
  std::uint64_t seed = 0;  // the sequence's own seed
  const Preset* preset = nullptr;
  Town town;
  TriangleMesh static_mesh;  // ground, sidewalks, buildings, trees, poles (world frame)
  std::vector<Actor> actors;
  std::vector<AgentSpec> agents;  // [0] = the learner

  /// The true T_world_from_sensor of agent `a` at time t.
  Eigen::Isometry3d sensor_pose(int a, double t) const;
};

/// Builds the world of one sequence. `duration_s` is how long it must stay valid (CAVs stay within
/// the preset's range of the learner over it). Deterministic in (preset, seed, sequence).
SequenceWorld generate_sequence(const Preset& preset, std::uint64_t seed, int sequence,
                                double duration_s);

}  // namespace lde::sim
