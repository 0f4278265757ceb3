#include "lde/labels/voxel_occupancy.hpp"

#include <algorithm>
#include <limits>
#include <string>

#include "lde/core/error.hpp"

namespace lde::labels {

namespace {

void validate_occupancy(const OccupancyOptions& o) {
  if (!(std::isfinite(o.voxel_size_m) && o.voxel_size_m > 0)) {
    throw ConfigError("", "voxel_size_m",
                      "must be finite and > 0, got " + std::to_string(o.voxel_size_m));
  }
  if (std::isnan(o.min_z_m)) throw ConfigError("", "min_z_m", "is NaN");
  if (!(std::isfinite(o.beam_gap_rad) && o.beam_gap_rad >= 0 && o.beam_gap_rad < 0.5)) {
    throw ConfigError("", "beam_gap_rad",
                      "must be in [0, 0.5) rad, got " + std::to_string(o.beam_gap_rad));
  }
  if (!o.sensor_origin.allFinite()) throw ConfigError("", "sensor_origin", "not finite");
}

}  // namespace

VoxelOccupancy::VoxelOccupancy(const OccupancyOptions& options) : options_(options) {
  validate_occupancy(options);
}

void VoxelOccupancy::set_options(const OccupancyOptions& options) {
  validate_occupancy(options);
  options_ = options;
  build({});
}

void VoxelOccupancy::grow() {
  const std::size_t capacity = slots_.empty() ? 1024 : 2 * slots_.size();
  slots_.assign(capacity, Slot{});
  const std::size_t mask = capacity - 1;
  for (std::size_t b = 0; b < brick_keys_.size(); ++b) {
    std::size_t s = hash(brick_keys_[b]) & mask;
    while (slots_[s].index >= 0) s = (s + 1) & mask;
    slots_[s] = {brick_keys_[b], static_cast<std::int64_t>(b)};
  }
}

std::int64_t VoxelOccupancy::find_or_insert_brick(std::uint64_t key) {
  // Keep the load factor at most 1/2 so probe sequences stay short.
  if (2 * (brick_keys_.size() + 1) > slots_.size()) grow();
  const std::size_t mask = slots_.size() - 1;
  std::size_t s = hash(key) & mask;
  for (;; s = (s + 1) & mask) {
    if (slots_[s].index < 0) break;
    if (slots_[s].key == key) return slots_[s].index;
  }
  const auto index = static_cast<std::int64_t>(bricks_.size());
  slots_[s] = {key, index};
  bricks_.push_back({});
  brick_keys_.push_back(key);
  return index;
}

bool VoxelOccupancy::occupied(const VoxelKey& key) const {
  const std::int64_t b = find_brick(brick_key(key));
  if (b < 0) return false;
  const std::uint16_t local = local_index(key);
  return ((bricks_[b][local >> 6] >> (local & 63)) & 1u) != 0;
}

void VoxelOccupancy::build(std::span<const float> xyzi) {
  if (xyzi.size() % 4 != 0) {
    throw DataError("", "points",
                    "cloud buffer of " + std::to_string(xyzi.size()) + " floats is not N×4");
  }
  const std::size_t n = xyzi.size() / 4;
  stats_ = {};
  stats_.points_in = n;
  std::fill(slots_.begin(), slots_.end(), Slot{});
  bricks_.clear();
  brick_keys_.clear();
  point_brick_.clear();
  point_local_.clear();
  point_xyz_.clear();
  // With the beam-gap fill a point usually lands in 1–3 voxels.
  const std::size_t expected = options_.beam_gap_rad > 0 ? 3 * n : n;
  point_brick_.reserve(expected);
  point_local_.reserve(expected);
  point_xyz_.reserve(expected);

  // LiDAR clouds come ordered by beam and azimuth: consecutive points mostly share a brick, so the
  // last brick is cached and the hash table is touched far less than once per point.
  std::uint64_t cached_key = ~std::uint64_t{0};
  std::int64_t cached_index = -1;
  const double s = options_.voxel_size_m;
  const double gap = options_.beam_gap_rad;
  const bool fill = gap > 0;
  for (std::size_t i = 0; i < n; ++i) {
    const float x = xyzi[4 * i], y = xyzi[4 * i + 1], z = xyzi[4 * i + 2];
    if (!(std::isfinite(x) && std::isfinite(y) && std::isfinite(z))) {
      ++stats_.points_non_finite;
      continue;
    }
    if (z < options_.min_z_m) {
      ++stats_.points_ground;
      continue;
    }
    const Eigen::Vector3f p(x, y, z);
    const auto occupy = [&](const VoxelKey& k) {
      const std::uint64_t bk = brick_key(k);
      if (bk != cached_key) {
        cached_key = bk;
        cached_index = find_or_insert_brick(bk);
      }
      const std::uint16_t local = local_index(k);
      std::uint64_t& word = bricks_[cached_index][local >> 6];
      const std::uint64_t bit = std::uint64_t{1} << (local & 63);
      stats_.occupied_voxels += (word & bit) == 0;
      word |= bit;
      point_brick_.push_back(static_cast<std::uint32_t>(cached_index));
      point_local_.push_back(local);
      point_xyz_.push_back(p);
    };
    // The same rounding as voxel_of, which the traversal uses (a multiply by 1/s could put a
    // point on a boundary into the neighbouring voxel).
    const Eigen::Vector3d pd(x, y, z);
    const VoxelKey k = voxel_of(pd, s);
    ++stats_.points_used;
    if (fill) {
      // The return stands for the surface up to half the angle to the next beam above and below.
      // Capped at 16 voxels each way, so a stray far return cannot fill a tall column.
      constexpr double kMaxFillVoxels = 16;
      const double half =
          std::min(0.5 * (pd - options_.sensor_origin).norm() * gap, kMaxFillVoxels * s);
      const std::int32_t z0 = static_cast<std::int32_t>(std::floor((pd.z() - half) / s));
      const std::int32_t z1 = static_cast<std::int32_t>(std::floor((pd.z() + half) / s));
      for (std::int32_t kz = z0; kz <= z1; ++kz) occupy({k.x, k.y, kz});
    } else {
      occupy(k);
    }
  }
  stats_.bricks = bricks_.size();

  // Counting sort of the used points by brick (CSR), for for_each_point.
  brick_begin_.assign(bricks_.size() + 1, 0);
  for (const std::uint32_t b : point_brick_) ++brick_begin_[b + 1];
  for (std::size_t b = 0; b < bricks_.size(); ++b) brick_begin_[b + 1] += brick_begin_[b];
  sorted_points_.resize(point_xyz_.size());
  sorted_local_.resize(point_xyz_.size());
  cursor_.assign(brick_begin_.begin(), brick_begin_.end() - 1);
  for (std::size_t i = 0; i < point_xyz_.size(); ++i) {
    const std::uint32_t dst = cursor_[point_brick_[i]]++;
    sorted_points_[dst] = point_xyz_[i];
    sorted_local_[dst] = point_local_[i];
  }

  // The dense brick-existence bitmap over the extent of the bricks.
  brick_dim_ = {0, 0, 0};
  brick_bits_.clear();
  bitmap_ = false;
  if (!bricks_.empty()) {
    std::array<std::int64_t, 3> hi{};
    brick_lo_.fill(std::numeric_limits<std::int64_t>::max());
    hi.fill(std::numeric_limits<std::int64_t>::min());
    for (const std::uint64_t key : brick_keys_) {
      const auto c = unpack_brick(key);
      for (int i = 0; i < 3; ++i) {
        brick_lo_[i] = std::min(brick_lo_[i], c[i]);
        hi[i] = std::max(hi[i], c[i]);
      }
    }
    for (int i = 0; i < 3; ++i) brick_dim_[i] = hi[i] - brick_lo_[i] + 1;
    // A stray far point would make the map huge: above 2^26 bricks (8 MiB) go without it
    // (computed in double: the product of three 21-bit extents can overflow 64 bits).
    const double cells = static_cast<double>(brick_dim_[0]) * static_cast<double>(brick_dim_[1]) *
                         static_cast<double>(brick_dim_[2]);
    bitmap_ = cells <= static_cast<double>(std::int64_t{1} << 26);
  }
  if (bitmap_) {
    const std::int64_t cells = brick_dim_[0] * brick_dim_[1] * brick_dim_[2];
    brick_bits_.assign(static_cast<std::size_t>((cells + 63) / 64), 0);
    for (const std::uint64_t key : brick_keys_) {
      const auto c = unpack_brick(key);
      const std::int64_t bit =
          ((c[2] - brick_lo_[2]) * brick_dim_[1] + (c[1] - brick_lo_[1])) * brick_dim_[0] +
          (c[0] - brick_lo_[0]);
      brick_bits_[bit >> 6] |= std::uint64_t{1} << (bit & 63);
    }
  }
}

}  // namespace lde::labels
