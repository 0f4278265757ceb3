#pragma once
// Triangle meshes of the simulated world: vehicles (rounded body + cabin + wheels, not cuboids),
// pedestrians, buildings, trees, poles. Every triangle carries a material (reflectivity, and the
// chance that a ray passes through it: tree crowns are porous).

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace lde::sim {

struct Material {
  float reflectivity = 0.3f;  // diffuse reflectivity at normal incidence, [0, 1]
  float porosity = 0.0f;      // probability that a ray passes through (vegetation), [0, 1)
};

struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<std::array<std::uint32_t, 3>> triangles;  // counter-clockwise seen from outside
  std::vector<Material> materials;                      // one per triangle

  std::size_t triangle_count() const { return triangles.size(); }
  bool empty() const { return triangles.empty(); }
  /// Appends `other` transformed by `T`.
  void append(const TriangleMesh& other, const Eigen::Affine3f& T = Eigen::Affine3f::Identity());
  /// Axis-aligned bounds (min, max); both zero for an empty mesh.
  std::pair<Eigen::Vector3f, Eigen::Vector3f> bounds() const;
};

/// A closed solid between two convex polygons (same vertex count, counter-clockwise seen from
/// above) at heights z0 < z1: a prism when they are equal, a frustum or wedge otherwise.
TriangleMesh make_loft(const std::vector<Eigen::Vector2f>& bottom, float z0,
                       const std::vector<Eigen::Vector2f>& top, float z1, Material material);
/// An axis-aligned box [x0,x1]×[y0,y1]×[z0,z1].
TriangleMesh make_box(float x0, float x1, float y0, float y1, float z0, float z1,
                      Material material);
/// A vertical `sides`-gon cylinder (vertices on the circle at angles k·2π/sides).
TriangleMesh make_cylinder(float cx, float cy, float radius, float z0, float z1, int sides,
                           Material material);
/// A low-poly ellipsoid (radii rx, ry, rz) around `c`.
TriangleMesh make_ellipsoid(const Eigen::Vector3f& c, float rx, float ry, float rz,
                            Material material);

/// Vehicle shapes by type: car, suv, van, truck, bus (unknown names use car).
/// The mesh is in the vehicle frame with the origin at the centre of its tight box: x forward,
/// its bounds are exactly [−l/2, l/2] × [−w/2, w/2] × [−h/2, h/2] (wheels touch the ground face,
/// the body the front, rear and sides, the roof the top).
TriangleMesh make_vehicle_mesh(const std::string& type, float l, float w, float h, float paint);
/// A walking person (legs, torso, head) with bounds exactly the l × w × h box, centred.
TriangleMesh make_pedestrian_mesh(float l, float w, float h, float reflectivity);

}  // namespace lde::sim
