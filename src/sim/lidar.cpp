#include "lde/sim/lidar.hpp"

#include <embree3/rtcore.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <string>
#include <thread>

#include "lde/core/error.hpp"
#include "lde/sim/rng.hpp"

namespace lde::sim {
namespace {

struct DeviceDeleter {
  void operator()(RTCDeviceTy* d) const { rtcReleaseDevice(d); }
};
struct SceneDeleter {
  void operator()(RTCSceneTy* s) const { rtcReleaseScene(s); }
};
using DeviceHandle = std::unique_ptr<RTCDeviceTy, DeviceDeleter>;
using SceneHandle = std::unique_ptr<RTCSceneTy, SceneDeleter>;

/// The process-wide Embree device (thread-safe; created on first use).
RTCDevice device() {
  static const DeviceHandle kDevice = [] {
    DeviceHandle d(rtcNewDevice(nullptr));
    if (!d) throw Error("Embree: cannot create a device (rtcNewDevice failed)");
    return d;
  }();
  return kDevice.get();
}

void check(RTCDevice d, const char* what) {
  const RTCError e = rtcGetDeviceError(d);
  if (e != RTC_ERROR_NONE)
    throw Error(std::string("Embree error ") + std::to_string(static_cast<int>(e)) + " in " + what);
}

constexpr double kPi = 3.14159265358979323846;
constexpr float kContinueEps = 1e-3f;  // m: restart a ray just past a surface it ignores
constexpr int kMaxContinues = 8;       // porous/ignored surfaces one ray may pass

}  // namespace

struct RayScene::Impl {
  SceneHandle scene;
  std::vector<std::vector<Material>> materials;  // per geometry, per triangle
  const RayScene* instanced = nullptr;
  unsigned instance_id = RTC_INVALID_GEOMETRY_ID;
};

RayScene::RayScene(const std::vector<TriangleMesh>& meshes, const RayScene* instanced)
    : impl_(std::make_unique<Impl>()) {
  RTCDevice d = device();
  impl_->scene.reset(rtcNewScene(d));
  check(d, "rtcNewScene");
  RTCScene s = impl_->scene.get();
  rtcSetSceneBuildQuality(s, RTC_BUILD_QUALITY_MEDIUM);
  impl_->instanced = instanced;
  impl_->materials.reserve(meshes.size());
  for (std::size_t i = 0; i < meshes.size(); ++i) {
    const TriangleMesh& m = meshes[i];
    impl_->materials.push_back(m.materials);
    if (m.empty()) continue;  // keeps geometry ids aligned with `meshes`
    RTCGeometry g = rtcNewGeometry(d, RTC_GEOMETRY_TYPE_TRIANGLE);
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0,
                                                          RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                                          m.vertices.size()));
    for (std::size_t k = 0; k < m.vertices.size(); ++k) {
      v[3 * k] = m.vertices[k].x();
      v[3 * k + 1] = m.vertices[k].y();
      v[3 * k + 2] = m.vertices[k].z();
    }
    auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0,
                                                               RTC_FORMAT_UINT3, 3 * sizeof(unsigned),
                                                               m.triangles.size()));
    for (std::size_t k = 0; k < m.triangles.size(); ++k)
      for (int c = 0; c < 3; ++c) idx[3 * k + c] = m.triangles[k][c];
    rtcCommitGeometry(g);
    rtcAttachGeometryByID(s, g, static_cast<unsigned>(i));
    rtcReleaseGeometry(g);
  }
  if (instanced) {
    RTCGeometry g = rtcNewGeometry(d, RTC_GEOMETRY_TYPE_INSTANCE);
    rtcSetGeometryInstancedScene(g, instanced->impl_->scene.get());
    const float identity[12] = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
    rtcSetGeometryTransform(g, 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, identity);
    rtcCommitGeometry(g);
    impl_->instance_id = static_cast<unsigned>(meshes.size());
    rtcAttachGeometryByID(s, g, impl_->instance_id);
    rtcReleaseGeometry(g);
  }
  rtcCommitScene(s);
  check(d, "building the ray-cast scene");
}

RayScene::~RayScene() = default;

std::size_t RayScene::geometry_count() const { return impl_->materials.size(); }

ScanResult scan(const RayScene& scene, const core::LidarSpec& lidar,
                const Eigen::Isometry3d& T_world_from_sensor, std::uint64_t seed,
                const ScanOptions& options) {
  const int beams = lidar.beams();
  const int steps = lidar.azimuth_steps;
  if (beams <= 0 || steps <= 0 || !(lidar.range_m > 0))
    throw Error("LiDAR spec: beams, azimuth steps and range must be positive");
  const RayScene::Impl& top = scene.impl();
  const RayScene::Impl* stat = top.instanced ? &top.instanced->impl() : nullptr;
  const std::size_t n_geom = top.materials.size();

  // Azimuth table: a full turn starts at −π; a sector is centred on +x.
  const double fov = lidar.horizontal_fov_deg * kPi / 180.0;
  std::vector<float> cos_az(steps), sin_az(steps);
  for (int a = 0; a < steps; ++a) {
    const double phi = -0.5 * fov + (a + 0.5) * fov / steps;
    cos_az[a] = static_cast<float>(std::cos(phi));
    sin_az[a] = static_cast<float>(std::sin(phi));
  }
  const Eigen::Matrix3f R = T_world_from_sensor.rotation().cast<float>();
  const Eigen::Vector3f origin = T_world_from_sensor.translation().cast<float>();
  const float range = static_cast<float>(lidar.range_m);
  const float sigma = options.noise ? static_cast<float>(lidar.range_noise_m) : 0.0f;
  const double dropout = options.noise ? lidar.dropout : 0.0;
  const double i_sigma = options.noise ? options.intensity_noise : 0.0;

  int threads = options.threads > 0 ? options.threads
                                    : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::min(threads, beams);

  std::vector<std::vector<float>> beam_points(beams);
  std::vector<std::vector<std::uint32_t>> counts(threads, std::vector<std::uint32_t>(n_geom, 0));
  std::atomic<int> next{0};

  const auto cast_beam = [&](int b, std::vector<float>& out, std::vector<std::uint32_t>& count) {
    Rng rng(derive_seed({seed, static_cast<std::uint64_t>(b)}));
    const double el = lidar.vertical_angles_deg[b] * kPi / 180.0;
    const float ce = static_cast<float>(std::cos(el)), se = static_cast<float>(std::sin(el));
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    out.reserve(4 * steps);
    for (int a = 0; a < steps; ++a) {
      const Eigen::Vector3f ds(ce * cos_az[a], ce * sin_az[a], se);
      const Eigen::Vector3f dw = R * ds;
      RTCRayHit rh;
      rh.ray.org_x = origin.x();
      rh.ray.org_y = origin.y();
      rh.ray.org_z = origin.z();
      rh.ray.dir_x = dw.x();
      rh.ray.dir_y = dw.y();
      rh.ray.dir_z = dw.z();
      rh.ray.tnear = 0.0f;
      rh.ray.time = 0.0f;
      rh.ray.mask = 0xFFFFFFFFu;
      rh.ray.id = 0;
      rh.ray.flags = 0;
      const Material* material = nullptr;
      int top_geom = -1;
      for (int attempt = 0; attempt <= kMaxContinues; ++attempt) {
        rh.ray.tfar = range;
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
        rtcIntersect1(top.scene.get(), &ctx, &rh);
        if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) break;
        const Material* m;
        int g = -1;
        if (rh.hit.instID[0] != RTC_INVALID_GEOMETRY_ID) {
          m = &stat->materials[rh.hit.geomID][rh.hit.primID];
        } else {
          g = static_cast<int>(rh.hit.geomID);
          m = &top.materials[g][rh.hit.primID];
        }
        const bool ignored = g >= 0 && g == options.exclude_geometry;
        if (ignored || (m->porosity > 0.0f && rng.uniform() < m->porosity)) {
          rh.ray.tnear = rh.ray.tfar + kContinueEps;
          if (rh.ray.tnear >= range) break;
          continue;
        }
        material = m;
        top_geom = g;
        break;
      }
      if (!material) continue;
      float r = rh.ray.tfar;
      if (sigma > 0.0f) r += sigma * static_cast<float>(rng.normal());
      if (dropout > 0.0 && rng.uniform() < dropout) continue;
      if (!(r > 0.0f) || r > range) continue;  // never a return beyond the range
      Eigen::Vector3f n(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
      const float nn = n.norm();
      const float cos_inc = nn > 0 ? std::abs(n.dot(dw)) / nn : 1.0f;
      // Lambertian return with a small specular floor; the material sets the level.
      double intensity = material->reflectivity * (0.15 + 0.85 * cos_inc);
      if (i_sigma > 0) intensity += i_sigma * rng.normal();
      intensity = std::clamp(intensity, 0.0, 1.0);
      const Eigen::Vector3f p = ds * r;
      out.insert(out.end(), {p.x(), p.y(), p.z(), static_cast<float>(intensity)});
      if (top_geom >= 0) ++count[top_geom];
    }
  };

  const auto worker = [&](int t) {
    for (int b = next++; b < beams; b = next++) cast_beam(b, beam_points[b], counts[t]);
  };
  if (threads == 1) {
    worker(0);
  } else {
    std::vector<std::thread> pool;
    pool.reserve(threads);
    for (int t = 0; t < threads; ++t) pool.emplace_back(worker, t);
    for (auto& th : pool) th.join();
  }

  ScanResult result;
  result.rays = static_cast<std::uint64_t>(beams) * steps;
  std::size_t total = 0;
  for (const auto& bp : beam_points) total += bp.size();
  result.cloud.xyzi.reserve(total);
  for (const auto& bp : beam_points) result.cloud.xyzi.insert(result.cloud.xyzi.end(), bp.begin(), bp.end());
  result.hits.assign(n_geom, 0);
  for (const auto& c : counts)
    for (std::size_t g = 0; g < n_geom; ++g) result.hits[g] += c[g];
  return result;
}

}  // namespace lde::sim
