#include "lde/core/box.hpp"

#include <cmath>
#include <numbers>

namespace lde::core {

double normalize_angle(double rad) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double a = std::fmod(rad + std::numbers::pi, kTwoPi);
  if (a < 0) a += kTwoPi;
  a -= std::numbers::pi;
  // fmod can land exactly on +π after the shift for inputs just below -π.
  if (a >= std::numbers::pi) a -= kTwoPi;
  return a;
}

std::array<Eigen::Vector2d, 4> Box3D::bev_corners() const {
  const double c = std::cos(yaw), s = std::sin(yaw);
  const double hl = 0.5 * l, hw = 0.5 * w;
  constexpr std::array<std::array<double, 2>, 4> kSigns{{{1, 1}, {-1, 1}, {-1, -1}, {1, -1}}};
  std::array<Eigen::Vector2d, 4> out;
  for (int i = 0; i < 4; ++i) {
    const double dx = kSigns[i][0] * hl, dy = kSigns[i][1] * hw;
    out[i] = {x + c * dx - s * dy, y + s * dx + c * dy};
  }
  return out;
}

std::array<Eigen::Vector3d, 8> Box3D::corners() const {
  const auto bev = bev_corners();
  std::array<Eigen::Vector3d, 8> out;
  for (int i = 0; i < 4; ++i) {
    out[i] = {bev[i].x(), bev[i].y(), z - 0.5 * h};
    out[i + 4] = {bev[i].x(), bev[i].y(), z + 0.5 * h};
  }
  return out;
}

Box3D Box3D::transformed(const Eigen::Isometry3d& T_b_from_a) const {
  const Eigen::Vector3d c = T_b_from_a * center();
  Box3D out = *this;
  out.x = c.x();
  out.y = c.y();
  out.z = c.z();
  out.yaw = normalize_angle(yaw + yaw_of(T_b_from_a));
  return out;
}

Box3D Box3D::normalized() const {
  Box3D out = *this;
  out.yaw = normalize_angle(yaw);
  return out;
}

Box3D Box3D::scaled(double factor) const {
  Box3D out = *this;
  out.l *= factor;
  out.w *= factor;
  out.h *= factor;
  return out;
}

bool Box3D::contains_bev(double px, double py) const {
  const double c = std::cos(yaw), s = std::sin(yaw);
  const double dx = px - x, dy = py - y;
  const double u = c * dx + s * dy;   // along the heading
  const double v = -s * dx + c * dy;  // across
  return std::abs(u) <= 0.5 * l && std::abs(v) <= 0.5 * w;
}

bool Box3D::contains(const Eigen::Vector3d& p) const {
  return std::abs(p.z() - z) <= 0.5 * h && contains_bev(p.x(), p.y());
}

double yaw_of(const Eigen::Isometry3d& T) {
  const Eigen::Matrix3d R = T.linear();
  return std::atan2(R(1, 0), R(0, 0));
}

Eigen::Isometry3d make_pose(double x, double y, double z, double roll, double pitch, double yaw) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}

}  // namespace lde::core
