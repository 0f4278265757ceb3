#include "lde/io/object_points.hpp"

#include <cmath>

namespace lde::io {

std::uint32_t count_points_in_box(const core::PointCloud& cloud,
                                  const Eigen::Isometry3d& T_world_from_sensor,
                                  const core::Box3D& box_world) {
  // Test in the box's own axes: p_box = R_boxᵀ·(T·p − c), with the box upright (yaw only).
  const Eigen::Isometry3d T_box_from_world =
      Eigen::Translation3d(box_world.center()) *
      Eigen::AngleAxisd(box_world.yaw, Eigen::Vector3d::UnitZ());
  const Eigen::Matrix4f M = (T_box_from_world.inverse() * T_world_from_sensor).matrix().cast<float>();
  const float hl = static_cast<float>(0.5 * box_world.l);
  const float hw = static_cast<float>(0.5 * box_world.w);
  const float hh = static_cast<float>(0.5 * box_world.h);
  std::uint32_t n = 0;
  const float* p = cloud.data();
  for (std::size_t i = 0, N = cloud.size(); i < N; ++i, p += 4) {
    const float u = M(0, 0) * p[0] + M(0, 1) * p[1] + M(0, 2) * p[2] + M(0, 3);
    if (std::abs(u) > hl) continue;
    const float v = M(1, 0) * p[0] + M(1, 1) * p[1] + M(1, 2) * p[2] + M(1, 3);
    if (std::abs(v) > hw) continue;
    const float w = M(2, 0) * p[0] + M(2, 1) * p[1] + M(2, 2) * p[2] + M(2, 3);
    if (std::abs(w) > hh) continue;
    ++n;
  }
  return n;
}

void count_object_points(core::Frame& frame) {
  for (auto& o : frame.objects) {
    o.points_per_agent.assign(frame.agents.size(), 0);
    for (std::size_t a = 0; a < frame.agents.size(); ++a)
      o.points_per_agent[a] = count_points_in_box(frame.agents[a].cloud,
                                                  frame.agents[a].T_world_from_sensor, o.box_world);
  }
}

}  // namespace lde::io
