// The simulator as a dataset: determinism, splits, agents, overlaps, tight boxes, hit counts,
// preset sizes, bad arguments.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"
#include "lde/sim/sim_dataset.hpp"

namespace lde::sim {
namespace {

SimOptions small(const std::string& preset, int sequences = 3, int frames = 4, int threads = 0) {
  SimOptions o = default_options(preset, 5);
  o.sequences = sequences;
  o.frames_per_sequence = frames;
  o.threads = threads;
  return o;
}

void expect_same_frame(const core::Frame& a, const core::Frame& b) {
  EXPECT_EQ(a.sequence, b.sequence);
  EXPECT_EQ(a.index, b.index);
  ASSERT_EQ(a.agents.size(), b.agents.size());
  for (std::size_t i = 0; i < a.agents.size(); ++i) {
    EXPECT_EQ(a.agents[i].cloud, b.agents[i].cloud);
    EXPECT_TRUE(a.agents[i].T_world_from_sensor.matrix() ==
                b.agents[i].T_world_from_sensor.matrix());
    EXPECT_EQ(a.agents[i].lidar, b.agents[i].lidar);
  }
  ASSERT_EQ(a.objects.size(), b.objects.size());
  for (std::size_t i = 0; i < a.objects.size(); ++i) {
    EXPECT_EQ(a.objects[i].id, b.objects[i].id);
    EXPECT_EQ(a.objects[i].box_world, b.objects[i].box_world);
    EXPECT_EQ(a.objects[i].points_per_agent, b.objects[i].points_per_agent);
  }
}

TEST(SimDataset, DeterministicAcrossRunsAndThreadCounts) {
  const SimDataset one(small("v2xsim", 2, 3, 1));
  const SimDataset many(small("v2xsim", 2, 3, 3));
  for (std::size_t i : {0u, 4u}) {
    const core::Frame a = one.frame(i);
    expect_same_frame(a, many.frame(i));
    expect_same_frame(a, SimDataset(small("v2xsim", 2, 3, 2)).frame(i));  // a fresh instance
  }
  // Another seed is another world.
  SimOptions other = small("v2xsim", 2, 3, 1);
  other.seed = 6;
  EXPECT_NE(SimDataset(other).frame(0).agents[0].cloud, one.frame(0).agents[0].cloud);
  // Frames within a sequence differ (time moves on).
  EXPECT_NE(one.frame(0).agents[0].cloud, one.frame(1).agents[0].cloud);
}

TEST(SimDataset, SizeSplitsAndInfo) {
  const SimDataset ds(small("source", 10, 3));
  EXPECT_EQ(ds.size(), 30u);
  EXPECT_EQ(ds.split("train").size(), 24u);
  EXPECT_EQ(ds.split("adaptation"), ds.split("train"));
  EXPECT_EQ(ds.split("val"), (std::vector<std::size_t>{24, 25, 26}));
  EXPECT_EQ(ds.split("test"), (std::vector<std::size_t>{27, 28, 29}));
  EXPECT_EQ(ds.split("all").size(), 30u);
  EXPECT_THROW((void)ds.split("bogus"), UsageError);
  EXPECT_EQ(ds.info().name, "sim:source:5");
  EXPECT_EQ(ds.info().domain, "source");
  EXPECT_EQ(SimDataset(small("dair")).info().bev_range,
            (core::BevRange{-100.8, 100.8, -40.0, 40.0}));
  EXPECT_THROW((void)ds.frame(30), UsageError);
  // The default sizes give the other stages enough data.
  EXPECT_GE(SimDataset(default_options("source")).size(), 500u);
  EXPECT_GE(SimDataset(default_options("v2xsim")).size(), 500u);
  EXPECT_GE(SimDataset(default_options("dair")).size(), 500u);
}

TEST(SimDataset, BadArgumentsAreUsageErrors) {
  EXPECT_THROW(default_options("carla"), UsageError);
  SimOptions o = small("source");
  o.frames_per_sequence = 0;
  EXPECT_THROW(SimDataset{o}, UsageError);
  o = small("source");
  o.sequences = -2;
  EXPECT_THROW(SimDataset{o}, UsageError);
  o = small("source");
  o.frames_per_sequence = 51;  // the traffic would leave the town
  EXPECT_THROW(SimDataset{o}, UsageError);
  o.frames_per_sequence = 50;
  EXPECT_NO_THROW(SimDataset{o});
  o = small("source");
  o.threads = -1;
  EXPECT_THROW(SimDataset{o}, UsageError);
  o = small("source");
  o.preset = "Source";
  EXPECT_THROW(SimDataset{o}, UsageError);
}

TEST(SimDataset, ParsesSimSpecs) {
  EXPECT_EQ(parse_sim_spec("sim:dair").preset, "dair");
  EXPECT_EQ(parse_sim_spec("sim:dair").seed, 0u);
  EXPECT_EQ(parse_sim_spec("sim:v2xsim:17").seed, 17u);
  EXPECT_EQ(parse_sim_spec("sim:source:3").sequences, default_options("source").sequences);
  EXPECT_THROW(parse_sim_spec("sim:v2xsim:x"), UsageError);
  EXPECT_THROW(parse_sim_spec("sim:v2xsim:-1"), UsageError);
  EXPECT_THROW(parse_sim_spec("sim:v2xsim:"), UsageError);
  EXPECT_THROW(parse_sim_spec("sim:nope"), UsageError);
  EXPECT_THROW(parse_sim_spec("source"), UsageError);
}

TEST(SimWorld, AgentsFollowThePreset) {
  for (const std::string& name : preset_names()) {
    const Preset& p = preset(name);
    for (int s = 0; s < 6; ++s) {
      const SequenceWorld w = generate_sequence(p, 11, s, 5.0);
      ASSERT_FALSE(w.agents.empty());
      EXPECT_EQ(w.agents[0].kind, core::AgentKind::vehicle) << name;
      int cavs = 0, rsus = 0;
      for (const auto& a : w.agents) (a.kind == core::AgentKind::vehicle ? cavs : rsus)++;
      EXPECT_GE(cavs, p.min_cavs) << name;
      EXPECT_LE(cavs, p.max_cavs) << name;
      EXPECT_EQ(rsus, p.roadside_unit ? 1 : 0) << name;
      // Every CAV within 70 m of the learner at every frame of the sequence.
      for (double t = 0; t <= 5.0; t += 0.1) {
        const Eigen::Vector3d L = w.sensor_pose(0, t).translation();
        for (std::size_t a = 1; a < w.agents.size(); ++a) {
          if (w.agents[a].kind != core::AgentKind::vehicle) continue;
          EXPECT_LE((w.sensor_pose(static_cast<int>(a), t).translation() - L).head<2>().norm(),
                    p.cav_range_m + 1e-9)
              << name;
        }
      }
      if (p.roadside_unit) {
        const auto& rsu = w.agents.back();
        EXPECT_DOUBLE_EQ(rsu.lidar.horizontal_fov_deg, 120.0);
        EXPECT_DOUBLE_EQ(rsu.rsu_pose.translation().z(), 6.0);
        // The learner is within the RSU's range and its sector at the start.
        const Eigen::Vector3d rel = rsu.rsu_pose.inverse() * w.sensor_pose(0, 0.0).translation();
        EXPECT_LT(rel.head<2>().norm(), rsu.lidar.range_m);
      }
      // The learner moves (it is in traffic), at an urban speed.
      const double v = w.actors[w.agents[0].actor].velocity.norm();
      EXPECT_GT(v, 5.0);
      EXPECT_LT(v, 15.0);
    }
  }
}

bool bev_overlap(const core::Box3D& a, const core::Box3D& b) {
  return core::bev_intersection_area(a, b) > 1e-9;
}

TEST(SimWorld, NoVehicleOverlapsAnotherOrABuilding) {
  for (const std::string& name : preset_names()) {
    for (int s = 0; s < 3; ++s) {
      const SequenceWorld w = generate_sequence(preset(name), 3, s, 5.0);
      std::vector<core::Box3D> buildings;
      for (const auto& b : w.town.buildings)
        buildings.push_back({0.5 * (b.x0 + b.x1), 0.5 * (b.y0 + b.y1), 0.5 * b.height_m,
                             b.x1 - b.x0, b.y1 - b.y0, b.height_m, 0.0});
      for (double t : {0.0, 2.5, 5.0}) {
        std::vector<core::Box3D> boxes;
        for (const auto& a : w.actors) boxes.push_back(a.box(t));
        for (std::size_t i = 0; i < boxes.size(); ++i) {
          for (std::size_t j = i + 1; j < boxes.size(); ++j) {
            if ((boxes[i].center() - boxes[j].center()).head<2>().norm() > 15.0) continue;
            EXPECT_FALSE(bev_overlap(boxes[i], boxes[j]))
                << name << " seq " << s << " t " << t << ": actors " << w.actors[i].id << " ("
                << w.actors[i].type << ") and " << w.actors[j].id << " (" << w.actors[j].type
                << ")";
          }
          for (const auto& b : buildings) {
            if (std::abs(boxes[i].x - b.x) > 0.5 * b.l + 8 ||
                std::abs(boxes[i].y - b.y) > 0.5 * b.w + 8)
              continue;
            EXPECT_FALSE(bev_overlap(boxes[i], b)) << name << " actor " << w.actors[i].id;
          }
        }
      }
      EXPECT_GT(w.town.buildings.size(), 20u) << name;
    }
  }
}

TEST(SimWorld, EveryMeshLiesInsideItsBoxAndTouchesIt) {
  const SequenceWorld w = generate_sequence(preset("dair"), 2, 0, 2.0);  // all vehicle types
  std::set<std::string> types;
  for (const auto& a : w.actors) {
    types.insert(a.type);
    for (double t : {0.0, 1.3}) {
      const core::Box3D box = a.box(t);
      const Eigen::Isometry3d T_box_from_world =
          core::make_pose(box.x, box.y, box.z, 0, 0, box.yaw).inverse();
      const Eigen::Isometry3d T_world_from_body = a.pose(t);
      Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e9), hi = -lo;
      for (const auto& v : a.mesh->vertices) {
        const Eigen::Vector3d p = T_box_from_world * (T_world_from_body * v.cast<double>());
        lo = lo.cwiseMin(p);
        hi = hi.cwiseMax(p);
      }
      const Eigen::Vector3d half(0.5 * box.l, 0.5 * box.w, 0.5 * box.h);
      constexpr double kEps = 2e-3;  // float mesh vertices
      for (int k = 0; k < 3; ++k) {
        EXPECT_GE(lo[k], -half[k] - kEps) << a.type << " axis " << k;  // inside
        EXPECT_LE(hi[k], half[k] + kEps) << a.type << " axis " << k;
        EXPECT_NEAR(lo[k], -half[k], kEps) << a.type << " axis " << k;  // touching every face
        EXPECT_NEAR(hi[k], half[k], kEps) << a.type << " axis " << k;
      }
    }
  }
  for (const std::string t : {"car", "van", "truck", "bus", "pedestrian"})
    EXPECT_TRUE(types.count(t)) << t;
}

TEST(SimDataset, HitCountsAgreeWithTheClouds) {
  for (const std::string& name : preset_names()) {
    SimOptions o = small(name, 1, 2);
    o.noise = false;  // exact surface points: a point lies in the box of what it hit
    const SimDataset ds(o);
    const core::Frame f = ds.frame(1);
    const FrameWorld fw = ds.frame_world(1);
    std::size_t total_hits = 0, learner_seen = 0;
    for (const auto& ob : f.objects) {
      ASSERT_EQ(ob.points_per_agent.size(), f.agents.size());
      const core::Box3D grown{ob.box_world.x,        ob.box_world.y,        ob.box_world.z,
                              ob.box_world.l + 2e-3, ob.box_world.w + 2e-3, ob.box_world.h + 2e-3,
                              ob.box_world.yaw};
      const double floor_z = ob.box_world.z - 0.5 * ob.box_world.h;
      for (std::size_t a = 0; a < f.agents.size(); ++a) {
        std::uint32_t inside = 0, inside_above_ground = 0;
        const auto& ag = f.agents[a];
        for (std::size_t k = 0; k < ag.cloud.size(); ++k) {
          const Eigen::Vector3d p = ag.T_world_from_sensor * ag.cloud.point(k).cast<double>();
          if (!grown.contains(p)) continue;
          ++inside;
          if (p.z() > floor_z + 0.03) ++inside_above_ground;
        }
        EXPECT_LE(inside_above_ground, ob.points_per_agent[a]) << name << " object " << ob.id;
        EXPECT_GE(inside, ob.points_per_agent[a]) << name << " object " << ob.id;
        total_hits += ob.points_per_agent[a];
      }
      if (ob.points_per_agent[0] > 0) ++learner_seen;
    }
    std::size_t total_points = 0;
    for (const auto& ag : f.agents) total_points += ag.cloud.size();
    EXPECT_LT(total_hits, total_points) << name;
    EXPECT_GT(learner_seen, 3u) << name;
    // The learner's own body is not an object; every other CAV is.
    const int learner_id = fw.world->actors[fw.world->agents[0].actor].id;
    for (const auto& ob : f.objects) EXPECT_NE(ob.id, learner_id);
  }
}

TEST(SimDataset, FrameContents) {
  const SimDataset ds(small("dair", 1, 2));
  const core::Frame f = ds.frame(1);
  EXPECT_EQ(f.sequence, "seq0000");
  EXPECT_EQ(f.index, 1);
  EXPECT_DOUBLE_EQ(f.timestamp_s, 0.1);
  ASSERT_EQ(f.agents.size(), 2u);
  EXPECT_EQ(f.agents[1].kind, core::AgentKind::infrastructure);
  EXPECT_FALSE(f.agents[1].box_world.has_value());
  ASSERT_TRUE(f.agents[0].box_world.has_value());
  const Preset& p = ds.preset();
  for (const auto& a : f.agents) {
    EXPECT_GT(a.cloud.size(), 1000u);
    // The RSU's cloud is in its virtual frame, the sensor rsu_mount − virtual_mount above it.
    const Eigen::Vector3f sensor(
        0.0F, 0.0F,
        a.kind == core::AgentKind::infrastructure
            ? static_cast<float>(a.lidar.mount_height_m - p.rsu_virtual_mount_m)
            : 0.0F);
    for (std::size_t k = 0; k < a.cloud.size(); ++k) {
      ASSERT_LE((a.cloud.point(k) - sensor).norm(), a.lidar.range_m + 1e-3);
      ASSERT_GE(a.cloud.intensity(k), 0.0f);
      ASSERT_LE(a.cloud.intensity(k), 1.0f);
    }
  }
  // Pose noise (dair: 0.2 m / 0.3°) on the RSU's broadcast pose only.
  SimOptions exact = small("dair", 1, 2);
  exact.noise = false;
  const core::Frame g = SimDataset(exact).frame(1);
  EXPECT_TRUE(f.agents[0].T_world_from_sensor.isApprox(g.agents[0].T_world_from_sensor, 1e-12));
  const double shift = (f.agents[1].T_world_from_sensor.translation() -
                        g.agents[1].T_world_from_sensor.translation())
                           .norm();
  EXPECT_GT(shift, 0.0);
  EXPECT_LT(shift, 1.5);
}

TEST(SimDataset, RoadsideCloudIsInItsVirtualLidarFrame) {
  // DAIR-V2X's convention: the RSU's cloud and pose are given in a frame at the vehicle LiDAR's
  // height, so that the ground lies where a detector's pillar range [−3, 1) expects it. The mast
  // is still 6 m high: the rays are cast from there, and the points stay where they hit.
  SimOptions o = small("dair", 1, 2);
  o.noise = false;
  const SimDataset ds(o);
  const core::Frame f = ds.frame(1);
  const FrameWorld fw = ds.frame_world(1);
  ASSERT_EQ(f.agents.size(), 2u);
  const auto& rsu = f.agents[1];
  ASSERT_EQ(rsu.kind, core::AgentKind::infrastructure);
  EXPECT_DOUBLE_EQ(rsu.lidar.mount_height_m, 6.0);
  EXPECT_NEAR(rsu.T_world_from_sensor.translation().z(), 1.9, 1e-9);
  const Eigen::Isometry3d mast = fw.world->agents.back().rsu_pose;
  EXPECT_NEAR((rsu.T_world_from_sensor.translation() - mast.translation()).head<2>().norm(), 0.0,
              1e-9);
  std::vector<float> z, world_z;
  for (std::size_t k = 0; k < rsu.cloud.size(); ++k) {
    z.push_back(rsu.cloud.point(k).z());
    world_z.push_back(
        static_cast<float>((rsu.T_world_from_sensor * rsu.cloud.point(k).cast<double>()).z()));
  }
  std::sort(z.begin(), z.end());
  std::sort(world_z.begin(), world_z.end());
  // Most returns are ground: at −1.9 in the virtual frame, at 0 in the world.
  EXPECT_NEAR(z[z.size() / 4], -1.9, 0.1);
  EXPECT_NEAR(world_z[world_z.size() / 4], 0.0, 0.1);
  const auto in_pillar_range = static_cast<double>(std::count_if(
      z.begin(), z.end(), [](float v) { return v >= -3.0F && v < 1.0F; }));
  EXPECT_GT(in_pillar_range / static_cast<double>(z.size()), 0.5);
  // The other presets have no RSU; nothing else moves.
  EXPECT_EQ(preset("source").rsu_virtual_mount_m, 0.0);
}

TEST(SimWorld, VehicleSizesFollowThePresetTable) {
  // Mean sizes over the vehicles of a few sequences (docs/simulator.md#presets): source cars
  // N(4.4, 1.85, 1.5) with 10 % vans; v2xsim N(4.9, 2.0, 1.75).
  const auto means = [](const std::string& name, const std::string& only_type) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int n = 0;
    for (int s = 0; s < 3; ++s) {
      const SequenceWorld w = generate_sequence(preset(name), 1, s, 1.0);
      for (const auto& a : w.actors) {
        if (a.cls != core::ObjectClass::vehicle) continue;
        if (!only_type.empty() && a.type != only_type) continue;
        sum += Eigen::Vector3d(a.l, a.w, a.h);
        ++n;
      }
    }
    EXPECT_GT(n, 300) << name;
    return Eigen::Vector3d(sum / n);
  };
  const Eigen::Vector3d cars = means("source", "car");
  EXPECT_NEAR(cars.x(), 4.4, 0.05);
  EXPECT_NEAR(cars.y(), 1.85, 0.02);
  EXPECT_NEAR(cars.z(), 1.5, 0.02);
  const Eigen::Vector3d v2x = means("v2xsim", "");
  EXPECT_NEAR(v2x.x(), 4.9, 0.08);
  EXPECT_NEAR(v2x.y(), 2.0, 0.03);
  EXPECT_NEAR(v2x.z(), 1.75, 0.03);
  EXPECT_GT(v2x.x() - means("source", "").x(), 0.3);
}

}  // namespace
}  // namespace lde::sim
