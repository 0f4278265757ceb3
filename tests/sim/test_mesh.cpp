// Vehicle and pedestrian meshes: tight boxes (inside and touching), not cuboids.
#include <gtest/gtest.h>

#include "lde/sim/mesh.hpp"

namespace lde::sim {
namespace {

void expect_tight(const TriangleMesh& m, float l, float w, float h, const std::string& what) {
  const auto [lo, hi] = m.bounds();
  constexpr float kEps = 1e-4f;
  EXPECT_NEAR(lo.x(), -0.5f * l, kEps) << what;
  EXPECT_NEAR(hi.x(), 0.5f * l, kEps) << what;
  EXPECT_NEAR(lo.y(), -0.5f * w, kEps) << what;
  EXPECT_NEAR(hi.y(), 0.5f * w, kEps) << what;
  EXPECT_NEAR(lo.z(), -0.5f * h, kEps) << what;
  EXPECT_NEAR(hi.z(), 0.5f * h, kEps) << what;
  EXPECT_EQ(m.materials.size(), m.triangles.size()) << what;
  for (const auto& t : m.triangles)
    for (auto i : t) EXPECT_LT(i, m.vertices.size()) << what;
}

TEST(Mesh, VehicleMeshesAreTightInTheirBox) {
  for (const std::string type : {"car", "suv", "van", "truck", "bus", "unknown"}) {
    for (const auto& [l, w, h] : std::vector<std::array<float, 3>>{{4.37f, 1.83f, 1.47f},
                                                                   {5.61f, 2.04f, 1.93f},
                                                                   {3.6f, 1.62f, 1.31f},
                                                                   {11.3f, 2.55f, 3.21f}}) {
      const TriangleMesh m = make_vehicle_mesh(type, l, w, h, 0.5f);
      expect_tight(m, l, w, h, type);
    }
  }
}

TEST(Mesh, VehiclesAreNotCuboids) {
  // No vertex at the top corners of the box: the roof is narrower than the body, the corners are
  // chamfered; a box tight around the mesh overshoots the surface there.
  for (const std::string type : {"car", "suv", "van", "truck", "bus"}) {
    const float l = 4.6f, w = 1.9f, h = 1.6f;
    const TriangleMesh m = make_vehicle_mesh(type, l, w, h, 0.5f);
    for (float sx : {-1.0f, 1.0f})
      for (float sy : {-1.0f, 1.0f}) {
        const Eigen::Vector3f corner(sx * l / 2, sy * w / 2, h / 2);
        const Eigen::Vector3f bottom(sx * l / 2, sy * w / 2, -h / 2);
        for (const auto& v : m.vertices) {
          EXPECT_GT((v - bottom).norm(), 0.05f) << type;
          if (type != "truck") {
            EXPECT_GT((v - corner).norm(), 0.05f) << type;
          }
        }
      }
  }
}

TEST(Mesh, PedestrianTight) {
  expect_tight(make_pedestrian_mesh(0.47f, 0.63f, 1.74f, 0.4f), 0.47f, 0.63f, 1.74f, "pedestrian");
}

TEST(Mesh, AppendTransformsAndOffsetsIndices) {
  TriangleMesh a = make_box(0, 1, 0, 1, 0, 1, {});
  const std::size_t nv = a.vertices.size(), nt = a.triangles.size();
  Eigen::Affine3f T = Eigen::Affine3f::Identity();
  T.translate(Eigen::Vector3f(10, 0, 0));
  a.append(make_box(0, 1, 0, 2, 0, 1, {0.9f, 0.0f}), T);
  EXPECT_EQ(a.vertices.size(), 2 * nv);
  EXPECT_EQ(a.triangles.back()[0] >= nv, true);
  const auto [lo, hi] = a.bounds();
  EXPECT_FLOAT_EQ(hi.x(), 11.0f);
  EXPECT_FLOAT_EQ(hi.y(), 2.0f);
  EXPECT_FLOAT_EQ(lo.x(), 0.0f);
  EXPECT_FLOAT_EQ(a.materials[nt].reflectivity, 0.9f);
  EXPECT_EQ(TriangleMesh{}.bounds().first, Eigen::Vector3f::Zero());
}

}  // namespace
}  // namespace lde::sim
