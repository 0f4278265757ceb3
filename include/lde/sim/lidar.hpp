#pragma once
// LiDAR ray casting with Embree 3 (docs/simulator.md#the-lidar): a static scene (the town, built
// once per sequence) instanced into a per-frame scene with the moving actors; beams cast in
// parallel with std::thread, one random stream per beam and results in fixed slots, so a scan does
// not depend on the thread count.

#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <vector>

#include "lde/core/frame.hpp"
#include "lde/sim/mesh.hpp"

namespace lde::sim {

/// A committed Embree scene. Geometry i of the scene is meshes[i] of the constructor; a scene may
/// also instance one static scene (which must outlive it). Thread-safe to scan from many threads.
class RayScene {
 public:
  /// `meshes` in world coordinates. `instanced` (optional): a static scene seen through it.
  explicit RayScene(const std::vector<TriangleMesh>& meshes, const RayScene* instanced = nullptr);
  ~RayScene();
  RayScene(const RayScene&) = delete;
  RayScene& operator=(const RayScene&) = delete;

  std::size_t geometry_count() const;

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

struct ScanOptions {
  int threads = 0;                // 0: hardware concurrency
  bool noise = true;              // range noise and dropout from the LidarSpec (off: exact returns)
  double intensity_noise = 0.02;  // σ of additive intensity noise (dimensionless)
  int exclude_geometry = -1;  // a geometry of the top scene its own rays ignore (the agent's body)
};

struct ScanResult {
  core::PointCloud cloud;           // sensor frame, beam-major order
  std::vector<std::uint32_t> hits;  // points kept per geometry of the top scene
  std::uint64_t rays = 0;           // rays cast (beams × steps)
};

/// Casts one scan of `lidar` from `T_world_from_sensor` into `scene`. `seed` fixes noise, dropout
/// and porosity draws (one stream per beam).
[[nodiscard]] ScanResult scan(const RayScene& scene, const core::LidarSpec& lidar,
                              const Eigen::Isometry3d& T_world_from_sensor, std::uint64_t seed,
                              const ScanOptions& options = {});

}  // namespace lde::sim
