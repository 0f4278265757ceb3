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
  // MEDIUM for both the town and a frame's actors: LOW built the actors' scene faster but made
  // the frame slower overall (bench_sim, BM_Frames).
  rtcSetSceneBuildQuality(s, RTC_BUILD_QUALITY_MEDIUM);
  impl_->instanced = instanced;
  impl_->materials.reserve(meshes.size());
  for (std::size_t i = 0; i < meshes.size(); ++i) {
    const TriangleMesh& m = meshes[i];
    impl_->materials.push_back(m.materials);
    if (m.empty()) continue;  // keeps geometry ids aligned with `meshes`
    RTCGeometry g = rtcNewGeometry(d, RTC_GEOMETRY_TYPE_TRIANGLE);
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(
        g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), m.vertices.size()));
    for (std::size_t k = 0; k < m.vertices.size(); ++k) {
      v[3 * k] = m.vertices[k].x();
      v[3 * k + 1] = m.vertices[k].y();
      v[3 * k + 2] = m.vertices[k].z();
    }
    auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
        g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), m.triangles.size()));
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

  int threads = options.threads > 0
                    ? options.threads
                    : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::min(threads, beams);

  std::vector<std::vector<float>> beam_points(beams);
  std::vector<std::vector<std::uint32_t>> counts(threads, std::vector<std::uint32_t>(n_geom, 0));
  std::atomic<int> next{0};

  // One surface hit: which geometry of the top scene (−1: the static town) and its material.
  struct Hit {
    float t;
    int geom;
    const Material* material;
    Eigen::Vector3f normal;
  };
  const auto resolve = [&](unsigned geom_id, unsigned inst_id, unsigned prim_id, float t, float nx,
                           float ny, float nz) -> Hit {
    if (inst_id != RTC_INVALID_GEOMETRY_ID)
      return {t, -1, &stat->materials[geom_id][prim_id], {nx, ny, nz}};
    const int g = static_cast<int>(geom_id);
    return {t, g, &top.materials[g][prim_id], {nx, ny, nz}};
  };
  // Whether a ray goes on past this surface: the agent's own body, or a porous one (one draw).
  const auto passes = [&](const Hit& h, Rng& rng) {
    if (h.geom >= 0 && h.geom == options.exclude_geometry) return true;
    return h.material->porosity > 0.0f && rng.uniform() < h.material->porosity;
  };

  const auto cast_beam = [&](int b, std::vector<float>& out, std::vector<std::uint32_t>& count) {
    Rng rng(derive_seed({seed, static_cast<std::uint64_t>(b)}));
    const double el = lidar.vertical_angles_deg[b] * kPi / 180.0;
    const float ce = static_cast<float>(std::cos(el)), se = static_cast<float>(std::sin(el));
    RTCIntersectContext ctx16, ctx1;
    rtcInitIntersectContext(&ctx16);
    ctx16.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;  // neighbouring azimuths: coherent packets
    rtcInitIntersectContext(&ctx1);
    out.reserve(4 * steps);
    constexpr int kPacket = 16;
    alignas(64) RTCRayHit16 packet;
    alignas(64) int valid[kPacket];
    Eigen::Vector3f ds[kPacket], dw[kPacket];
    for (int a0 = 0; a0 < steps; a0 += kPacket) {
      const int n = std::min(kPacket, steps - a0);
      for (int k = 0; k < kPacket; ++k) {
        valid[k] = k < n ? -1 : 0;
        const int a = std::min(a0 + k, steps - 1);
        ds[k] = Eigen::Vector3f(ce * cos_az[a], ce * sin_az[a], se);
        dw[k] = R * ds[k];
        packet.ray.org_x[k] = origin.x();
        packet.ray.org_y[k] = origin.y();
        packet.ray.org_z[k] = origin.z();
        packet.ray.dir_x[k] = dw[k].x();
        packet.ray.dir_y[k] = dw[k].y();
        packet.ray.dir_z[k] = dw[k].z();
        packet.ray.tnear[k] = 0.0f;
        packet.ray.tfar[k] = range;
        packet.ray.time[k] = 0.0f;
        packet.ray.mask[k] = 0xFFFFFFFFu;
        packet.ray.id[k] = static_cast<unsigned>(k);
        packet.ray.flags[k] = 0;
        packet.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
        packet.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
      }
      rtcIntersect16(valid, top.scene.get(), &ctx16, &packet);
      for (int k = 0; k < n; ++k) {
        if (packet.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID) continue;
        Hit h =
            resolve(packet.hit.geomID[k], packet.hit.instID[0][k], packet.hit.primID[k],
                    packet.ray.tfar[k], packet.hit.Ng_x[k], packet.hit.Ng_y[k], packet.hit.Ng_z[k]);
        bool found = true;
        // Rare: the ray goes on past its first surface; follow it alone.
        for (int attempt = 0; passes(h, rng); ++attempt) {
          found = false;
          if (attempt >= kMaxContinues) break;
          RTCRayHit rh;
          rh.ray.org_x = origin.x();
          rh.ray.org_y = origin.y();
          rh.ray.org_z = origin.z();
          rh.ray.dir_x = dw[k].x();
          rh.ray.dir_y = dw[k].y();
          rh.ray.dir_z = dw[k].z();
          rh.ray.tnear = h.t + kContinueEps;
          rh.ray.tfar = range;
          rh.ray.time = 0.0f;
          rh.ray.mask = 0xFFFFFFFFu;
          rh.ray.id = 0;
          rh.ray.flags = 0;
          rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
          rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
          if (rh.ray.tnear >= range) break;
          rtcIntersect1(top.scene.get(), &ctx1, &rh);
          if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) break;
          h = resolve(rh.hit.geomID, rh.hit.instID[0], rh.hit.primID, rh.ray.tfar, rh.hit.Ng_x,
                      rh.hit.Ng_y, rh.hit.Ng_z);
          found = true;
        }
        if (!found) continue;
        float r = h.t;
        if (sigma > 0.0f) r += sigma * static_cast<float>(rng.normal());
        if (dropout > 0.0 && rng.uniform() < dropout) continue;
        if (!(r > 0.0f) || r > range) continue;  // never a return beyond the range
        const float nn = h.normal.norm();
        const float cos_inc = nn > 0 ? std::abs(h.normal.dot(dw[k])) / nn : 1.0f;
        // Lambertian return with a small floor; the material sets the level.
        double intensity = h.material->reflectivity * (0.15 + 0.85 * cos_inc);
        if (i_sigma > 0) intensity += i_sigma * rng.normal();
        intensity = std::clamp(intensity, 0.0, 1.0);
        const Eigen::Vector3f p = ds[k] * r;
        out.insert(out.end(), {p.x(), p.y(), p.z(), static_cast<float>(intensity)});
        if (h.geom >= 0) ++count[h.geom];
      }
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
  for (const auto& bp : beam_points)
    result.cloud.xyzi.insert(result.cloud.xyzi.end(), bp.begin(), bp.end());
  result.hits.assign(n_geom, 0);
  for (const auto& c : counts)
    for (std::size_t g = 0; g < n_geom; ++g) result.hits[g] += c[g];
  return result;
}

}  // namespace lde::sim
