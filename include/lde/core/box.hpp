#pragma once

#include <Eigen/Geometry>
#include <array>

namespace lde::core {

/// Wraps an angle to [-π, π).
double normalize_angle(double rad);

/// An oriented 3-D box (docs/architecture.md#conventions): (x, y, z) is the centre; l along the
/// heading, w across, h vertical (metres); yaw counter-clockwise from +x (radians, kept in [-π, π)
/// by `normalized`).
struct Box3D {
  double x = 0, y = 0, z = 0;
  double l = 0, w = 0, h = 0;
  double yaw = 0;

  Eigen::Vector3d center() const { return {x, y, z}; }

  /// The 8 corners: 0–3 bottom, 4–7 top, each counter-clockwise seen from above starting at the
  /// front-left corner (+l/2, +w/2): front-left, rear-left, rear-right, front-right.
  std::array<Eigen::Vector3d, 8> corners() const;

  /// The 4 BEV corners (x, y), counter-clockwise (same order as corners 0–3).
  std::array<Eigen::Vector2d, 4> bev_corners() const;

  /// The box expressed in another frame: `T_b_from_a * box_in_a`. Only the yaw of the rotation is
  /// applied to the heading (boxes stay upright), as every detection dataset does.
  Box3D transformed(const Eigen::Isometry3d& T_b_from_a) const;

  /// Same box with yaw wrapped to [-π, π).
  Box3D normalized() const;

  /// Box with l, w, h scaled by `factor`, centre and yaw kept.
  Box3D scaled(double factor) const;

  /// True if the point lies inside (boundary included).
  bool contains(const Eigen::Vector3d& p) const;
  /// True if the BEV projection of the point lies inside the BEV footprint.
  bool contains_bev(double px, double py) const;

  double bev_area() const { return l * w; }
  double volume() const { return l * w * h; }

  bool operator==(const Box3D&) const = default;
};

/// Yaw (rotation about z) of a pose, radians.
double yaw_of(const Eigen::Isometry3d& T);

/// A pose from x, y, z (m) and roll, pitch, yaw (rad), R = Rz(yaw)·Ry(pitch)·Rx(roll).
Eigen::Isometry3d make_pose(double x, double y, double z, double roll, double pitch, double yaw);

}  // namespace lde::core
