#include "lde/sim/presets.hpp"

#include <limits>

#include "lde/core/error.hpp"

// The values and which of them are this project's choice: docs/simulator.md#presets.
namespace lde::sim {
namespace {

core::LidarSpec spinning(int beams, double top_deg, double bottom_deg, double range_m,
                         double mount_m, double noise_m, double dropout) {
  core::LidarSpec s;
  s.vertical_angles_deg = core::LidarSpec::uniform_angles(beams, top_deg, bottom_deg);
  s.azimuth_steps = 1024;  // given for source and v2xsim; not for dair: the same
  s.horizontal_fov_deg = 360.0;
  s.range_m = range_m;
  s.mount_height_m = mount_m;
  s.range_noise_m = noise_m;
  s.dropout = dropout;
  return s;
}

// Pedestrians are the same in every domain (occluders and distractors, not evaluated).
ActorType pedestrian() { return {"pedestrian", 1.0, {0.5, 0.08}, {0.6, 0.08}, {1.72, 0.08}}; }

Preset make_source() {
  Preset p;
  p.name = "source";
  p.role = "pretraining (OPV2V-like)";
  p.min_cavs = 2;
  p.max_cavs = 5;
  // 64 beams, +2°…−24.9°, 1024 steps, 120 m, mount 1.9 m, σ 0.02 m, drop 2 %.
  p.vehicle_lidar = spinning(64, 2.0, -24.9, 120.0, 1.9, 0.02, 0.02);
  // Cars l≈N(4.4,0.3) w≈N(1.85,0.1) h≈N(1.5,0.1), 10 % vans; van sizes are ours (a panel van).
  p.vehicle_types = {{"car", 0.9, {4.4, 0.3}, {1.85, 0.1}, {1.5, 0.1}},
                     {"van", 0.1, {5.0, 0.3}, {2.0, 0.1}, {1.95, 0.1}}};
  p.pedestrian_type = pedestrian();
  p.block_min_m = 70.0;  // blocks 70–100 m, 2-lane roads
  p.block_max_m = 100.0;
  p.lanes_per_direction = 1;
  p.moving_per_100m_lane = 5.0;
  p.queue_mean = 1.5;
  p.parked_probability = 0.35;
  p.pedestrians_per_100m = 0.5;  // ours: few here, more in v2xsim
  p.bev_range = {-51.2, 51.2, -51.2, 51.2};
  return p;
}

Preset make_v2xsim() {
  Preset p = make_source();
  p.name = "v2xsim";
  p.role = "target 1 (V2X-Sim-like)";
  p.min_cavs = 3;  // 3–5 CAVs
  p.max_cavs = 5;
  // 32 beams, +10°…−30°, 1024 steps, 70 m, mount 1.7 m, σ 0.03 m, drop 8 %.
  p.vehicle_lidar = spinning(32, 10.0, -30.0, 70.0, 1.7, 0.03, 0.08);
  // SUV/van/truck mix l≈N(4.9,0.6) w≈N(2.0,0.15) h≈N(1.75,0.2): one overall
  // distribution, the type named from the drawn length (type_by_length).
  p.vehicle_types = {{"mix", 1.0, {4.9, 0.6}, {2.0, 0.15}, {1.75, 0.2}}};
  p.type_by_length = {
      {5.0, "suv"}, {5.6, "van"}, {std::numeric_limits<double>::infinity(), "truck"}};
  p.block_min_m = 50.0;  // blocks 50–80 m
  p.block_max_m = 80.0;
  p.moving_per_100m_lane = 7.5;  // 50 % denser traffic
  p.queue_mean = 2.25;
  p.parked_probability = 0.6;  // more parked cars
  p.pedestrians_per_100m = 2.0;
  p.bev_range = {-51.2, 51.2, -51.2, 51.2};
  return p;
}

Preset make_dair() {
  Preset p = make_source();
  p.name = "dair";
  p.role = "target 2 (DAIR-V2X-like)";
  p.min_cavs = 1;  // 1 vehicle + 1 roadside unit at an intersection
  p.max_cavs = 1;
  p.roadside_unit = true;
  // Vehicle 40 beams +15°…−25°, 100 m, mount 1.9 m; σ 0.05 m, drop 10 %.
  p.vehicle_lidar = spinning(40, 15.0, -25.0, 100.0, 1.9, 0.05, 0.10);
  // RSU 128 beams 0°…−40°, 120° horizontal FoV, 150 m, mount 6 m. 1024 steps over
  // the 120° sector (0.12°: roadside LiDARs are denser than the vehicles').
  p.rsu_lidar = spinning(128, 0.0, -40.0, 150.0, 6.0, 0.05, 0.10);
  p.rsu_lidar.horizontal_fov_deg = 120.0;
  // DAIR-V2X gives the infrastructure cloud in a "virtual LiDAR" frame whose ground lies where a
  // vehicle LiDAR's does (its infrastructure-only detectors use the vehicle range z ∈ [−3, 1] and
  // the car anchor at z −1.78): the RSU's cloud is written at the vehicle mount, 1.9 m.
  p.rsu_virtual_mount_m = p.vehicle_lidar.mount_height_m;
  p.pose_noise_xy_m = 0.2;  // pose noise 0.2 m / 0.3°
  p.pose_noise_yaw_deg = 0.3;
  // car/van/truck/bus mix (shares and sizes are ours: typical Chinese urban arterial traffic,
  // sizes of common models).
  p.vehicle_types = {{"car", 0.7, {4.6, 0.3}, {1.85, 0.1}, {1.5, 0.1}},
                     {"van", 0.15, {5.2, 0.3}, {2.0, 0.1}, {2.1, 0.15}},
                     {"truck", 0.1, {7.5, 1.0}, {2.4, 0.1}, {3.0, 0.25}},
                     {"bus", 0.05, {11.0, 0.8}, {2.55, 0.05}, {3.2, 0.08}}};
  p.type_by_length.clear();
  p.lanes_per_direction = 2;  // 4-lane roads
  p.moving_per_100m_lane = 5.0;
  p.queue_mean = 1.5;
  p.parked_probability = 0.2;
  p.pedestrians_per_100m = 1.0;
  p.bev_range = {-100.8, 100.8, -40.0, 40.0};
  return p;
}

}  // namespace

const std::vector<std::string>& preset_names() {
  static const std::vector<std::string> kNames{"source", "v2xsim", "dair"};
  return kNames;
}

const Preset& preset(const std::string& name) {
  static const Preset kSource = make_source();
  static const Preset kV2xsim = make_v2xsim();
  static const Preset kDair = make_dair();
  if (name == "source") return kSource;
  if (name == "v2xsim") return kV2xsim;
  if (name == "dair") return kDair;
  throw UsageError("unknown simulator preset '" + name + "' (known: source, v2xsim, dair)");
}

std::array<double, 3> mean_vehicle_size(const Preset& p) {
  std::array<double, 3> m{0, 0, 0};
  double total = 0;
  for (const auto& t : p.vehicle_types) {
    m[0] += t.share * t.length_m.mean;
    m[1] += t.share * t.width_m.mean;
    m[2] += t.share * t.height_m.mean;
    total += t.share;
  }
  if (total <= 0) throw Error("preset " + p.name + " has no vehicle types");
  for (auto& v : m) v /= total;
  return m;
}

}  // namespace lde::sim
