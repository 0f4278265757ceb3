#include "lde/sim/mesh.hpp"

#include <algorithm>
#include <cmath>

namespace lde::sim {
namespace {

constexpr float kPi = 3.14159265358979f;

// Materials of vehicle parts (diffuse reflectivity at 905 nm; glass returns little).
constexpr float kGlassReflectivity = 0.06f;
constexpr float kTyreReflectivity = 0.04f;

using Poly = std::vector<Eigen::Vector2f>;

/// A rectangle [x0,x1]×[y0,y1] with chamfered corners (cx along x, cy along y), counter-clockwise.
Poly chamfered_rect(float x0, float x1, float y0, float y1, float cx, float cy) {
  return {{x1, y0 + cy}, {x1, y1 - cy}, {x1 - cx, y1}, {x0 + cx, y1},
          {x0, y1 - cy}, {x0, y0 + cy}, {x0 + cx, y0}, {x1 - cx, y0}};
}

/// A wheel: an octagon in the x–z plane (a vertex at the bottom, so it touches z = 0) extruded
/// across y from y0 to y1.
TriangleMesh make_wheel(float cx, float radius, float y0, float y1) {
  Poly p;
  for (int k = 0; k < 8; ++k) {
    const float a = -0.5f * kPi + k * 2.0f * kPi / 8.0f;
    p.emplace_back(cx + radius * std::cos(a), radius + radius * std::sin(a));
  }
  // Extrude along local z, then rotate +90° about x: (x, y, z) -> (x, -z, y).
  TriangleMesh m = make_loft(p, -y1, p, -y0, {kTyreReflectivity, 0.0f});
  for (auto& v : m.vertices) v = Eigen::Vector3f(v.x(), -v.z(), v.y());
  return m;
}

}  // namespace

void TriangleMesh::append(const TriangleMesh& other, const Eigen::Affine3f& T) {
  const auto base = static_cast<std::uint32_t>(vertices.size());
  vertices.reserve(vertices.size() + other.vertices.size());
  for (const auto& v : other.vertices) vertices.push_back(T * v);
  for (const auto& t : other.triangles)
    triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
  materials.insert(materials.end(), other.materials.begin(), other.materials.end());
}

std::pair<Eigen::Vector3f, Eigen::Vector3f> TriangleMesh::bounds() const {
  if (vertices.empty()) return {Eigen::Vector3f::Zero(), Eigen::Vector3f::Zero()};
  Eigen::Vector3f lo = vertices[0], hi = vertices[0];
  for (const auto& v : vertices) {
    lo = lo.cwiseMin(v);
    hi = hi.cwiseMax(v);
  }
  return {lo, hi};
}

TriangleMesh make_loft(const Poly& bottom, float z0, const Poly& top, float z1, Material material) {
  TriangleMesh m;
  const auto n = static_cast<std::uint32_t>(bottom.size());
  for (const auto& p : bottom) m.vertices.emplace_back(p.x(), p.y(), z0);
  for (const auto& p : top) m.vertices.emplace_back(p.x(), p.y(), z1);
  for (std::uint32_t i = 0; i < n; ++i) {
    const std::uint32_t j = (i + 1) % n;
    m.triangles.push_back({i, j, n + j});
    m.triangles.push_back({i, n + j, n + i});
  }
  for (std::uint32_t k = 1; k + 1 < n; ++k) {
    m.triangles.push_back({0, k + 1, k});          // bottom, facing down
    m.triangles.push_back({n, n + k, n + k + 1});  // top, facing up
  }
  m.materials.assign(m.triangles.size(), material);
  return m;
}

TriangleMesh make_box(float x0, float x1, float y0, float y1, float z0, float z1,
                      Material material) {
  const Poly r{{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}};
  return make_loft(r, z0, r, z1, material);
}

TriangleMesh make_cylinder(float cx, float cy, float radius, float z0, float z1, int sides,
                           Material material) {
  Poly p;
  for (int k = 0; k < sides; ++k) {
    const float a = k * 2.0f * kPi / sides;
    p.emplace_back(cx + radius * std::cos(a), cy + radius * std::sin(a));
  }
  return make_loft(p, z0, p, z1, material);
}

TriangleMesh make_ellipsoid(const Eigen::Vector3f& c, float rx, float ry, float rz,
                            Material material) {
  constexpr int kSlices = 8, kStacks = 5;
  TriangleMesh m;
  m.vertices.emplace_back(c + Eigen::Vector3f(0, 0, rz));  // 0: top pole
  for (int s = 1; s < kStacks; ++s) {
    const float phi = kPi * s / kStacks;
    for (int k = 0; k < kSlices; ++k) {
      const float a = 2.0f * kPi * k / kSlices;
      m.vertices.emplace_back(c + Eigen::Vector3f(rx * std::sin(phi) * std::cos(a),
                                                  ry * std::sin(phi) * std::sin(a),
                                                  rz * std::cos(phi)));
    }
  }
  m.vertices.emplace_back(c - Eigen::Vector3f(0, 0, rz));  // bottom pole
  const auto ring = [&](int s, int k) {
    return static_cast<std::uint32_t>(1 + (s - 1) * kSlices + (k % kSlices));
  };
  const auto bottom = static_cast<std::uint32_t>(m.vertices.size() - 1);
  for (int k = 0; k < kSlices; ++k) {
    m.triangles.push_back({0, ring(1, k), ring(1, k + 1)});
    m.triangles.push_back({bottom, ring(kStacks - 1, k + 1), ring(kStacks - 1, k)});
  }
  for (int s = 1; s + 1 < kStacks; ++s) {
    for (int k = 0; k < kSlices; ++k) {
      m.triangles.push_back({ring(s, k), ring(s + 1, k), ring(s + 1, k + 1)});
      m.triangles.push_back({ring(s, k), ring(s + 1, k + 1), ring(s, k + 1)});
    }
  }
  m.materials.assign(m.triangles.size(), material);
  return m;
}

TriangleMesh make_vehicle_mesh(const std::string& type, float l, float w, float h, float paint) {
  // Built standing on z = 0, returned centred on the box.
  const auto centred = [h](TriangleMesh& mesh) {
    for (auto& v : mesh.vertices) v.z() -= 0.5f * h;
    return std::move(mesh);
  };
  const Material body{paint, 0.0f};
  const Material glass{kGlassReflectivity, 0.0f};
  const float x0 = -0.5f * l, x1 = 0.5f * l, y0 = -0.5f * w, y1 = 0.5f * w;
  const bool heavy = type == "truck" || type == "bus";
  // Wheels: radius from the type, never more than a quarter of the height.
  const float r = std::min(heavy ? 0.5f : (type == "car" ? 0.32f : 0.36f), 0.25f * h);
  const float tyre_w = heavy ? 0.3f : 0.22f;
  const float overhang = std::max(r + 0.15f, (heavy ? 0.2f : 0.17f) * l);
  const float clearance = 0.7f * r;  // the body starts above the wheel centre's lower half

  TriangleMesh m;
  for (float wx : {x1 - overhang, x0 + overhang}) {
    m.append(make_wheel(wx, r, y0 + 0.03f, y0 + 0.03f + tyre_w));
    m.append(make_wheel(wx, r, y1 - 0.03f - tyre_w, y1 - 0.03f));
  }

  const float cy = std::min(0.3f, 0.15f * w);
  if (type == "truck") {
    // Chassis, a cab at the front (lower, chamfered) and a cargo box behind it (the full height).
    const float deck = clearance + 0.45f;
    m.append(make_loft(chamfered_rect(x0, x1, y0, y1, 0.2f, 0.1f), clearance,
                       chamfered_rect(x0, x1, y0, y1, 0.2f, 0.1f), deck, body));
    const float cab_rear = x1 - std::max(1.6f, 0.24f * l);
    const Poly cab = chamfered_rect(cab_rear, x1, y0 + 0.04f, y1 - 0.04f, 0.25f, cy);
    const Poly cab_top = chamfered_rect(cab_rear, x1 - 0.35f, y0 + 0.12f, y1 - 0.12f, 0.2f, cy);
    m.append(make_loft(cab, deck, cab, deck + 0.55f * (0.85f * h - deck), body));
    m.append(make_loft(cab, deck + 0.55f * (0.85f * h - deck), cab_top, 0.85f * h, glass));
    m.append(make_box(x0, cab_rear - 0.15f, y0, y1, deck, h, body));
    return centred(m);
  }
  if (type == "bus") {
    const Poly foot = chamfered_rect(x0, x1, y0, y1, 0.35f, cy);
    const Poly roof = chamfered_rect(x0 + 0.15f, x1 - 0.25f, y0 + 0.12f, y1 - 0.12f, 0.35f, cy);
    const float belt = clearance + 0.35f * (h - clearance);
    m.append(make_loft(foot, clearance, foot, belt, body));
    m.append(make_loft(foot, belt, foot, 0.92f * h, glass));
    m.append(make_loft(foot, 0.92f * h, roof, h, body));
    return centred(m);
  }
  // Passenger shapes: a body with chamfered corners and a rounded shoulder, then a narrower
  // glass cabin (a frustum) whose roof is the top of the box.
  struct Shape {
    float belt;                   // shoulder height / h
    float base_rear, base_front;  // cabin base, fraction of l from the centre
    float roof_rear, roof_front;  // cabin roof
  };
  Shape s{0.60f, -0.36f, 0.20f, -0.28f, 0.02f};  // car (sedan)
  if (type == "suv") s = {0.58f, -0.45f, 0.18f, -0.44f, 0.0f};
  if (type == "van") s = {0.42f, -0.49f, 0.30f, -0.48f, 0.16f};
  const float belt = s.belt * h;
  const float shoulder = belt - std::min(0.12f, 0.25f * (belt - clearance));
  const Poly foot = chamfered_rect(x0, x1, y0, y1, std::min(0.45f, 0.1f * l), cy);
  const Poly shoulder_top =
      chamfered_rect(x0 + 0.08f, x1 - 0.15f, y0 + 0.06f, y1 - 0.06f, std::min(0.45f, 0.1f * l), cy);
  m.append(make_loft(foot, clearance, foot, shoulder, body));
  m.append(make_loft(foot, shoulder, shoulder_top, belt, body));
  const Poly cabin_base =
      chamfered_rect(s.base_rear * l, s.base_front * l, y0 + 0.1f, y1 - 0.1f, 0.1f, 0.15f);
  const Poly cabin_roof =
      chamfered_rect(s.roof_rear * l, s.roof_front * l, y0 + 0.22f, y1 - 0.22f, 0.1f, 0.12f);
  m.append(make_loft(cabin_base, belt, cabin_roof, h, glass));
  return centred(m);
}

TriangleMesh make_pedestrian_mesh(float l, float w, float h, float reflectivity) {
  const Material cloth{reflectivity, 0.0f};
  const auto ellipse = [](float a, float b, float dx) {
    Poly p;
    for (int k = 0; k < 8; ++k) {
      const float t = k * 2.0f * kPi / 8.0f;
      p.emplace_back(dx + a * std::cos(t), b * std::sin(t));
    }
    return p;
  };
  TriangleMesh m;
  // Legs (two narrow prisms), torso (the widest part, reaching l and w), head.
  const Poly leg_l = ellipse(0.3f * l, 0.14f * w, 0.0f);
  Poly leg_a = leg_l, leg_b = leg_l;
  for (auto& p : leg_a) p.y() += 0.22f * w;
  for (auto& p : leg_b) p.y() -= 0.22f * w;
  m.append(make_loft(leg_a, 0.0f, leg_a, 0.48f * h, cloth));
  m.append(make_loft(leg_b, 0.0f, leg_b, 0.48f * h, cloth));
  const Poly torso = ellipse(0.5f * l, 0.5f * w, 0.0f);
  m.append(make_loft(torso, 0.48f * h, torso, 0.84f * h, cloth));
  const Poly head = ellipse(0.2f * l, 0.18f * w, 0.0f);
  m.append(make_loft(head, 0.86f * h, head, h, {0.3f, 0.0f}));
  for (auto& v : m.vertices) v.z() -= 0.5f * h;
  return m;
}

}  // namespace lde::sim
