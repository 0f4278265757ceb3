#pragma once
// The simulator's domain presets (docs/simulator.md#presets). The values are fixed so that no one
// tunes the data to the method; those that neither the paper nor the imitated dataset gives are
// chosen here once, with a comment, marked * in docs/simulator.md and measured in
// docs/results.md ("Simulator").

#include <array>
#include <string>
#include <utility>
#include <vector>

#include "lde/core/frame.hpp"

namespace lde::sim {

/// A truncated normal N(mean, sd) clipped to mean ± 3 sd.
struct Normal {
  double mean = 0.0;
  double sd = 0.0;
};

/// One vehicle (or pedestrian) type: its share of the mix and its size distribution (metres).
struct ActorType {
  std::string name;    // car, van, suv, truck, bus, pedestrian
  double share = 1.0;  // relative frequency within its class
  Normal length_m, width_m, height_m;
};

/// Everything that differs between domains.
struct Preset {
  std::string name;  // source, v2xsim, dair
  std::string role;

  // Agents (docs/simulator.md#presets).
  int min_cavs = 2;  // connected vehicles including the learner
  int max_cavs = 5;
  bool roadside_unit = false;  // dair: one RSU at an intersection
  double cav_range_m = 70.0;   // CAVs stay within this distance of the learner (OpenCOOD)

  core::LidarSpec vehicle_lidar;
  core::LidarSpec rsu_lidar;       // used when roadside_unit
  double rsu_yaw_jitter_deg = 10;  // RSU heading around the intersection diagonal
  /// Height above the ground of the frame the RSU's cloud and pose are given in (its "virtual
  /// LiDAR", DAIR-V2X's convention): the physical sensor position lowered to this height, axes
  /// unchanged. A detector's pillar range is set for a vehicle-mounted sensor (z ∈ [−3, 1) with
  /// the ground near −1.9); in the physical frame of a 6 m mast the ground is at −6 and every car
  /// falls below it. 0: the physical frame.
  double rsu_virtual_mount_m = 0.0;

  // Pose noise on the broadcast poses of agents 1.. (dair: 0.2 m / 0.3°). The scan is
  // cast from the true pose; the learner's own pose is exact (its labels live in its frame).
  double pose_noise_xy_m = 0.0;
  double pose_noise_yaw_deg = 0.0;

  // Vehicle types (class vehicle) and pedestrians (class pedestrian).
  std::vector<ActorType> vehicle_types;
  /// When not empty, the type's name comes from the drawn length: the first entry whose bound is
  /// above it (v2xsim draws one overall size distribution for its SUV/van/truck mix).
  std::vector<std::pair<double, std::string>> type_by_length;
  ActorType pedestrian_type;

  // Town.
  double block_min_m = 70.0;  // block edge length range
  double block_max_m = 100.0;
  int lanes_per_direction = 1;  // 2-lane roads: 1 each way
  double lane_width_m = 3.5;
  double parking_width_m = 2.4;  // parking strip along each curb
  double sidewalk_width_m = 3.5;
  int blocks_per_side = 5;  // town = blocks_per_side² blocks

  // Traffic and clutter densities.
  double moving_per_100m_lane = 5.0;  // moving vehicles per 100 m of green lane
  double queue_mean = 1.5;            // mean queued vehicles per red approach lane
  double parked_probability = 0.35;   // chance that a parking slot is taken
  double pedestrians_per_100m = 1.0;  // per 100 m of sidewalk
  double tree_spacing_m = 12.0;
  double pole_spacing_m = 30.0;
  double building_gap_probability = 0.3;  // chance of a gap after each building

  core::BevRange bev_range;  // the learner's detection range
};

/// The names of the built-in presets, in order.
const std::vector<std::string>& preset_names();

/// The preset with this name; throws UsageError naming the known presets.
const Preset& preset(const std::string& name);

/// The share-weighted mean length, width and height (m) of a preset's vehicle types: the
/// domain's size statistics (what SN, Wang et al. 2020, takes from car-sales data).
std::array<double, 3> mean_vehicle_size(const Preset& preset);

}  // namespace lde::sim
