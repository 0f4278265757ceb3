#pragma once
// Points per object per agent, computed from the clouds. The real datasets do not ship these
// counts (V2X-Sim's num_lidar_pts is over all agents, OPV2V and DAIR have none), yet the
// evaluation's visibility rule (docs/evaluation.md: ≥ k points in the learner's scan) needs them,
// so the readers count the points of each agent's cloud that fall inside each object's box.

#include <Eigen/Geometry>
#include <cstdint>

#include "lde/core/frame.hpp"

namespace lde::io {

/// Points of `cloud` (sensor frame, pose `T_world_from_sensor`) inside `box_world` (boundary
/// included).
std::uint32_t count_points_in_box(const core::PointCloud& cloud,
                                  const Eigen::Isometry3d& T_world_from_sensor,
                                  const core::Box3D& box_world);

/// Sets `points_per_agent` of every object of `frame` (aligned with frame.agents) from the clouds.
void count_object_points(core::Frame& frame);

}  // namespace lde::io
