#pragma once
// Sparse voxel occupancy of one LiDAR cloud and an exact voxel traversal (Amanatides & Woo, "A Fast
// Voxel Traversal Algorithm for Ray Tracing", Eurographics 1987), used by the FoV filter's
// line-of-sight test (docs/fov_filter.md).
//
// Storage: occupied voxels are grouped in bricks of 8×8×8 voxels (a 512-bit mask each) kept in an
// open-addressing hash table keyed by the brick coordinates, so memory is proportional to the
// occupied space, not to the scene extent (plus a dense one-bit-per-brick map over the points'
// extent that lets a traversal skip empty bricks without hashing). The points of every brick are
// kept (sorted by brick), so a caller can ask which points make a voxel occupied (the filter's "the
// target's own points do not occupy" rule) without rebuilding the occupancy per target.

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

namespace lde::labels {

/// Integer voxel coordinates: voxel (i, j, k) covers [i·s, (i+1)·s) × [j·s, (j+1)·s) × [k·s,
/// (k+1)·s) for voxel size s, in the cloud's frame.
struct VoxelKey {
  std::int32_t x = 0, y = 0, z = 0;
  bool operator==(const VoxelKey&) const = default;
};

/// The voxel containing `p` (metres) for voxel size `voxel_m`.
inline VoxelKey voxel_of(const Eigen::Vector3d& p, double voxel_m) {
  return {static_cast<std::int32_t>(std::floor(p.x() / voxel_m)),
          static_cast<std::int32_t>(std::floor(p.y() / voxel_m)),
          static_cast<std::int32_t>(std::floor(p.z() / voxel_m))};
}

/// Amanatides–Woo traversal of the segment from `a` to `b` (metres) through a grid of voxel size
/// `voxel_m`. Calls `visit(key, t_in, t_out)` for every voxel the segment passes through, in order
/// along the segment, with the segment parameters t ∈ [0, 1] where it enters and leaves the voxel;
/// stops early when `visit` returns false. Returns false if stopped early, true otherwise.
///
/// Exact: every voxel whose interior the segment crosses is visited. Where the segment passes
/// exactly through an edge or a corner of the grid, the voxel it only touches there (t_in == t_out)
/// is visited too, so the traversal is conservative, never missing a voxel.
template <class Visit>
bool traverse_voxels(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double voxel_m,
                     Visit&& visit) {
  const Eigen::Vector3d d = b - a;
  VoxelKey v = voxel_of(a, voxel_m);
  const VoxelKey last = voxel_of(b, voxel_m);
  std::array<std::int32_t, 3> cur{v.x, v.y, v.z};
  const std::array<std::int32_t, 3> end{last.x, last.y, last.z};
  std::array<int, 3> step{};
  std::array<double, 3> t_max{};
  std::array<double, 3> t_delta{};
  constexpr double kInf = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i) {
    if (d[i] > 0) {
      step[i] = 1;
      t_max[i] = ((cur[i] + 1) * voxel_m - a[i]) / d[i];
      t_delta[i] = voxel_m / d[i];
    } else if (d[i] < 0) {
      step[i] = -1;
      t_max[i] = (cur[i] * voxel_m - a[i]) / d[i];
      t_delta[i] = -voxel_m / d[i];
    } else {
      step[i] = 0;
      t_max[i] = kInf;
      t_delta[i] = kInf;
    }
  }
  double t_in = 0.0;
  // Bound the number of steps by the voxels between the end points, so rounding in t_max can never
  // make the loop overshoot or run forever.
  std::int64_t steps_left = std::abs(static_cast<std::int64_t>(end[0]) - cur[0]) +
                            std::abs(static_cast<std::int64_t>(end[1]) - cur[1]) +
                            std::abs(static_cast<std::int64_t>(end[2]) - cur[2]);
  while (true) {
    // Step along the axis whose boundary comes first, among the axes that have not yet reached
    // the end voxel (so rounding at a near-tie can never step past the end).
    int axis = -1;
    for (int i = 0; i < 3; ++i) {
      if (cur[i] != end[i] && (axis < 0 || t_max[i] < t_max[axis])) axis = i;
    }
    const double t_out = axis < 0 ? 1.0 : std::min(t_max[axis], 1.0);
    if (!visit(VoxelKey{cur[0], cur[1], cur[2]}, t_in, t_out)) return false;
    if (steps_left == 0) return true;
    --steps_left;
    if (axis < 0) return true;  // unreachable: steps_left > 0 means some axis is not at its end
    cur[axis] += step[axis];
    t_in = t_out;
    t_max[axis] += t_delta[axis];
  }
}

struct OccupancyOptions {
  double voxel_size_m = 0.2;  // voxel edge, m (docs/fov_filter.md)
  /// Points with z below this (cloud frame, m) do not occupy (the ground rule); -inf keeps all.
  double min_z_m = -std::numeric_limits<double>::infinity();
  /// Beam-gap fill: a return at range r also occupies the voxels of its column within
  /// ±r·beam_gap_rad/2 in z (at most 16 voxels each way), closing the vertical gaps a ring-by-ring
  /// LiDAR leaves in a surface (radians; 0 = off, each point occupies its own voxel only).
  double beam_gap_rad = 0.0;
  Eigen::Vector3d sensor_origin = Eigen::Vector3d::Zero();  // for r in the beam-gap fill, m
};

/// Which points of a cloud were used.
struct OccupancyStats {
  std::size_t points_in = 0;          // points given
  std::size_t points_used = 0;        // points that occupy a voxel
  std::size_t points_non_finite = 0;  // NaN/Inf coordinates: ignored
  std::size_t points_ground = 0;      // below min_z_m: ignored
  std::size_t occupied_voxels = 0;
  std::size_t bricks = 0;
};

/// The set of voxels holding at least one (non-ground, finite) point of a cloud.
class VoxelOccupancy {
 public:
  /// Throws ConfigError for a voxel size that is not finite and > 0 or a NaN min_z_m.
  explicit VoxelOccupancy(const OccupancyOptions& options = {});

  /// Changes the options for the next build (validated as by the constructor); the contents are
  /// cleared. Keeps the memory, so one object can serve frame after frame.
  void set_options(const OccupancyOptions& options);

  /// Replaces the contents with the occupancy of `xyzi` (N×4 float32 [x, y, z, i], metres).
  /// Points with a non-finite coordinate are ignored and counted. Reuses memory across calls.
  void build(std::span<const float> xyzi);

  bool occupied(const VoxelKey& key) const;

  /// Calls `f(const Eigen::Vector3f&)` for every point that makes `key` occupied (none for a free
  /// voxel). Stops early when `f` returns false; returns false in that case.
  template <class F>
  bool for_each_point(const VoxelKey& key, F&& f) const {
    const std::int64_t b = find_brick(brick_key(key));
    if (b < 0) return true;
    const std::uint16_t local = local_index(key);
    for (std::uint32_t i = brick_begin_[b]; i < brick_begin_[b + 1]; ++i) {
      if (sorted_local_[i] == local && !f(sorted_points_[i])) return false;
    }
    return true;
  }

  /// Amanatides–Woo traversal from `a` to `b` (metres) returning the first occupied voxel for
  /// which `blocks(key)` is true, with the segment parameter where the segment enters it; only
  /// voxels entered at t < `t_limit` count. Returns false when there is none.
  template <class Blocks>
  bool first_blocking(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double t_limit,
                      Blocks&& blocks, VoxelKey* hit = nullptr, double* t_hit = nullptr) const {
    if (bricks_.empty()) return false;
    const double s = options_.voxel_size_m;
    const Eigen::Vector3d d = b - a;
    bool found = false;
    // Two levels: the outer traversal walks bricks (8×8×8 voxels) and skips the empty ones; inside
    // an occupied brick the same Amanatides–Woo walk runs over its voxels, with the voxel
    // boundaries of the one global grid (so the voxels visited are exactly those of a voxel-level
    // traversal of the whole segment).
    traverse_voxels(
        a, b, s * (1 << kBrickBits), [&](const VoxelKey& bk, double tb_in, double tb_out) {
          if (tb_in >= t_limit) return false;
          if (!brick_may_exist(bk.x, bk.y, bk.z)) return true;
          const std::int64_t idx = find_brick(pack_brick(bk.x, bk.y, bk.z));
          if (idx < 0) return true;
          const std::uint64_t* mask = bricks_[idx].data();
          const std::array<std::int32_t, 3> lo{bk.x << kBrickBits, bk.y << kBrickBits,
                                               bk.z << kBrickBits};
          const VoxelKey v0 = voxel_of(a + tb_in * d, s);
          std::array<std::int32_t, 3> c{v0.x, v0.y, v0.z};
          std::array<int, 3> step{};
          std::array<double, 3> t_max{}, t_delta{};
          for (int i = 0; i < 3; ++i) {
            c[i] = std::clamp(c[i], lo[i], lo[i] + kBrickMask);  // the entry point lies on a face
            if (d[i] > 0) {
              step[i] = 1;
              t_max[i] = ((c[i] + 1) * s - a[i]) / d[i];
              t_delta[i] = s / d[i];
            } else if (d[i] < 0) {
              step[i] = -1;
              t_max[i] = (c[i] * s - a[i]) / d[i];
              t_delta[i] = -s / d[i];
            } else {
              t_max[i] = std::numeric_limits<double>::infinity();
              t_delta[i] = t_max[i];
            }
          }
          double t_in = tb_in;
          while (true) {
            const std::uint16_t local = static_cast<std::uint16_t>(
                ((c[0] & kBrickMask) << 6) | ((c[1] & kBrickMask) << 3) | (c[2] & kBrickMask));
            if ((mask[local >> 6] >> (local & 63)) & 1u) {
              const VoxelKey k{c[0], c[1], c[2]};
              if (blocks(k)) {
                found = true;
                if (hit) *hit = k;
                if (t_hit) *t_hit = t_in;
                return false;
              }
            }
            int axis = t_max[1] < t_max[0] ? 1 : 0;
            if (t_max[2] < t_max[axis]) axis = 2;
            const double t_next = t_max[axis];
            if (t_next >= tb_out || t_next >= t_limit) return tb_out < t_limit;
            c[axis] += step[axis];
            if (c[axis] < lo[axis] || c[axis] > lo[axis] + kBrickMask) return true;
            t_in = t_next;
            t_max[axis] += t_delta[axis];
          }
        });
    return found;
  }

  const OccupancyOptions& options() const { return options_; }
  const OccupancyStats& stats() const { return stats_; }

 private:
  static constexpr int kBrickBits = 3;  // 8×8×8 voxels per brick
  static constexpr std::int32_t kBrickMask = (1 << kBrickBits) - 1;

  /// Brick coordinates packed into a key: 21 bits per axis, offset to be non-negative (±2^20
  /// bricks of 8 voxels, ±335 km at 0.2 m).
  static std::uint64_t pack_brick(std::int32_t bx, std::int32_t by, std::int32_t bz) {
    constexpr std::int64_t kOffset = std::int64_t{1} << 20;
    const auto ux = static_cast<std::uint64_t>(bx + kOffset) & 0x1FFFFF;
    const auto uy = static_cast<std::uint64_t>(by + kOffset) & 0x1FFFFF;
    const auto uz = static_cast<std::uint64_t>(bz + kOffset) & 0x1FFFFF;
    return (ux << 42) | (uy << 21) | uz;
  }
  static std::array<std::int64_t, 3> unpack_brick(std::uint64_t key) {
    constexpr std::int64_t kOffset = std::int64_t{1} << 20;
    return {static_cast<std::int64_t>((key >> 42) & 0x1FFFFF) - kOffset,
            static_cast<std::int64_t>((key >> 21) & 0x1FFFFF) - kOffset,
            static_cast<std::int64_t>(key & 0x1FFFFF) - kOffset};
  }
  static std::uint64_t brick_key(const VoxelKey& k) {
    return pack_brick(k.x >> kBrickBits, k.y >> kBrickBits, k.z >> kBrickBits);
  }
  static std::uint16_t local_index(const VoxelKey& k) {
    return static_cast<std::uint16_t>(((k.x & kBrickMask) << 6) | ((k.y & kBrickMask) << 3) |
                                      (k.z & kBrickMask));
  }
  static std::uint64_t hash(std::uint64_t x) {  // splitmix64 finaliser
    x ^= x >> 30;
    x *= 0xbf58476d1ce4e5b9ULL;
    x ^= x >> 27;
    x *= 0x94d049bb133111ebULL;
    x ^= x >> 31;
    return x;
  }
  /// Index of the brick, or -1.
  std::int64_t find_brick(std::uint64_t key) const {
    if (slots_.empty()) return -1;
    const std::size_t mask = slots_.size() - 1;
    for (std::size_t s = hash(key) & mask;; s = (s + 1) & mask) {
      const Slot& slot = slots_[s];
      if (slot.index < 0) return -1;
      if (slot.key == key) return slot.index;
    }
  }
  /// False when brick (bx, by, bz) certainly holds no point (outside the points' extent or not
  /// marked in the dense existence bitmap); a cheap test before the hash lookup.
  bool brick_may_exist(std::int32_t bx, std::int32_t by, std::int32_t bz) const {
    if (!bitmap_) return true;
    const std::int64_t ix = static_cast<std::int64_t>(bx) - brick_lo_[0];
    const std::int64_t iy = static_cast<std::int64_t>(by) - brick_lo_[1];
    const std::int64_t iz = static_cast<std::int64_t>(bz) - brick_lo_[2];
    if (ix < 0 || iy < 0 || iz < 0 || ix >= brick_dim_[0] || iy >= brick_dim_[1] ||
        iz >= brick_dim_[2]) {
      return false;
    }
    const std::int64_t bit = (iz * brick_dim_[1] + iy) * brick_dim_[0] + ix;
    return (brick_bits_[bit >> 6] >> (bit & 63)) & 1u;
  }
  std::int64_t find_or_insert_brick(std::uint64_t key);
  void grow();

  struct Slot {
    std::uint64_t key = 0;
    std::int64_t index = -1;  // into bricks_; -1 = empty slot
  };

  OccupancyOptions options_;
  OccupancyStats stats_;
  std::vector<Slot> slots_;                           // hash table, power-of-two size
  std::vector<std::array<std::uint64_t, 8>> bricks_;  // 512-bit occupancy mask per brick
  std::vector<std::uint64_t> brick_keys_;             // key of each brick (for rehashing)
  std::vector<std::uint32_t> brick_begin_;            // CSR offsets into sorted_*, size bricks+1
  std::vector<Eigen::Vector3f> sorted_points_;        // used points, grouped by brick
  std::vector<std::uint16_t> sorted_local_;           // their voxel index within the brick
  std::array<std::int64_t, 3> brick_lo_{};            // extent of the bricks (brick coordinates)
  std::array<std::int64_t, 3> brick_dim_{};           // 0 when empty
  std::vector<std::uint64_t> brick_bits_;             // dense existence bitmap over that extent
  bool bitmap_ = false;                               // false: too large an extent, not built
  std::vector<std::uint32_t> point_brick_;            // scratch: brick of each used point
  std::vector<std::uint16_t> point_local_;            // scratch: its voxel within the brick
  std::vector<Eigen::Vector3f> point_xyz_;            // scratch
  std::vector<std::uint32_t> cursor_;                 // scratch
};

}  // namespace lde::labels
