#include "lde/labels/fov_filter.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <numeric>
#include <string>

#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"
#include "lde/core/log.hpp"
#include "lde/labels/geometry.hpp"
#include "lde/labels/voxel_occupancy.hpp"

namespace lde::labels {

double shrink_factor(double distance_m, const ShrinkOptions& o) {
  // eq. (7): distant boxes shrink more, ε → ε_min.
  return o.eps_min + (o.eps_max - o.eps_min) * std::exp(-o.lambda_per_m * distance_m);
}

namespace {

void require(bool ok, const char* key, const std::string& reason) {
  if (!ok) throw ConfigError("", key, reason);
}

std::string num(double v) { return std::to_string(v); }

bool finite_box(const core::Box3D& b) {
  return std::isfinite(b.x) && std::isfinite(b.y) && std::isfinite(b.z) && std::isfinite(b.l) &&
         std::isfinite(b.w) && std::isfinite(b.h) && std::isfinite(b.yaw);
}

// Half-length along a segment below which an intersection counts as touching only (m).
constexpr double kTouchM = 1e-6;

}  // namespace

void validate(const FovFilterOptions& o) {
  const auto& e = o.eps;
  require(e.eps_max > 0 && e.eps_max <= 1, "eps.eps_max",
          "must be in (0, 1], got " + num(e.eps_max));
  require(e.eps_min > 0 && e.eps_min <= e.eps_max, "eps.eps_min",
          "must be in (0, eps_max], got " + num(e.eps_min));
  require(std::isfinite(e.lambda_per_m) && e.lambda_per_m >= 0, "eps.lambda_per_m",
          "must be finite and >= 0 (1/m), got " + num(e.lambda_per_m));
  require(o.sensor_origin.allFinite(), "sensor_origin", "must be finite");
  require(o.range_m > 0 && !std::isnan(o.range_m), "range_m",
          "must be > 0 (m), got " + num(o.range_m));
  require(o.horizontal_fov_deg > 0 && o.horizontal_fov_deg <= 360, "horizontal_fov_deg",
          "must be in (0, 360], got " + num(o.horizontal_fov_deg));
  require(std::isfinite(o.mount_height_m) && o.mount_height_m > 0, "mount_height_m",
          "must be finite and > 0 (m), got " + num(o.mount_height_m));
  require(std::isfinite(o.voxel_size_m) && o.voxel_size_m > 0, "voxel_size_m",
          "must be finite and > 0 (m), got " + num(o.voxel_size_m));
  require(std::isfinite(o.own_box_margin_m) && o.own_box_margin_m >= 0, "own_box_margin_m",
          "must be finite and >= 0 (m), got " + num(o.own_box_margin_m));
  require(std::isfinite(o.ground_clearance_m) && o.ground_clearance_m >= 0, "ground_clearance_m",
          "must be finite and >= 0 (m), got " + num(o.ground_clearance_m));
  require(std::isfinite(o.beam_gap_deg) && o.beam_gap_deg >= 0 && o.beam_gap_deg < 20,
          "beam_gap_deg", "must be in [0, 20) degrees, got " + num(o.beam_gap_deg));
  require(std::isfinite(o.min_overlap_m2) && o.min_overlap_m2 >= 0, "min_overlap_m2",
          "must be finite and >= 0 (m²), got " + num(o.min_overlap_m2));
}

FovFilterOptions options_for_lidar(const core::LidarSpec& lidar, FovFilterOptions base) {
  base.range_m = lidar.range_m;
  base.horizontal_fov_deg = lidar.horizontal_fov_deg;
  base.mount_height_m = lidar.mount_height_m;
  return base;
}

double mean_beam_gap_deg(const core::LidarSpec& lidar) {
  const auto& a = lidar.vertical_angles_deg;
  if (a.size() < 2) return 0.0;
  const auto [lo, hi] = std::minmax_element(a.begin(), a.end());
  return (*hi - *lo) / static_cast<double>(a.size() - 1);
}

std::string_view to_string(Verdict v) {
  switch (v) {
    case Verdict::kept:
      return "kept";
    case Verdict::out_of_range:
      return "out_of_range";
    case Verdict::not_visible:
      return "not_visible";
    case Verdict::overlapping:
      return "overlapping";
  }
  return "?";
}

FovFilterCounts& FovFilterCounts::operator+=(const FovFilterCounts& o) {
  input += o.input;
  kept += o.kept;
  out_of_range += o.out_of_range;
  not_visible += o.not_visible;
  overlapping += o.overlapping;
  return *this;
}

FovFilterWorkspace::FovFilterWorkspace() : occupancy_(std::make_unique<VoxelOccupancy>()) {}
FovFilterWorkspace::~FovFilterWorkspace() = default;

FovFilterResult fov_filter(std::span<const core::Box3D> boxes, const core::PointCloud& cloud,
                           const FovFilterOptions& options) {
  FovFilterWorkspace workspace;
  return fov_filter(boxes, cloud, options, workspace);
}

FovFilterResult fov_filter(std::span<const core::Box3D> boxes, const core::PointCloud& cloud,
                           const FovFilterOptions& options, FovFilterWorkspace& workspace) {
  validate(options);
  const std::size_t n = boxes.size();
  for (std::size_t i = 0; i < n; ++i) {
    const core::Box3D& b = boxes[i];
    if (!finite_box(b)) throw DataError("", "boxes[" + std::to_string(i) + "]", "non-finite value");
    if (!(b.l > 0 && b.w > 0 && b.h > 0)) {
      throw DataError("", "boxes[" + std::to_string(i) + "]",
                      "size must be > 0, got l=" + num(b.l) + " w=" + num(b.w) + " h=" + num(b.h));
    }
  }

  FovFilterResult result;
  result.counts.input = n;
  result.verdicts.resize(n);
  if (n == 0) return result;

  const Eigen::Vector3d& origin = options.sensor_origin;
  std::vector<PreparedBox> shrunken(n);
  for (std::size_t i = 0; i < n; ++i) {
    BoxVerdict& v = result.verdicts[i];
    v.distance_m = (boxes[i].center() - origin).norm();
    v.shrink = options.shrink ? shrink_factor(v.distance_m, options.eps) : 1.0;
    v.shrunken = boxes[i].scaled(v.shrink);
    shrunken[i] = PreparedBox(v.shrunken);
  }
  // Step 1: ascending distance; ties by input index, so the result does not depend on sort details.
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return result.verdicts[a].distance_m < result.verdicts[b].distance_m;
  });

  const bool use_boxes = options.line_of_sight && options.los_boxes;
  const bool use_points = options.line_of_sight && options.los_points;
  OccupancyOptions occ_options;
  occ_options.voxel_size_m = options.voxel_size_m;
  occ_options.beam_gap_rad = options.beam_gap_deg * std::numbers::pi / 180.0;
  occ_options.sensor_origin = origin;
  if (options.exclude_ground) {
    occ_options.min_z_m = origin.z() - options.mount_height_m + options.ground_clearance_m;
  }
  VoxelOccupancy& occupancy = workspace.occupancy();
  occupancy.set_options(occ_options);
  if (use_points) {
    occupancy.build(cloud.span());
    const OccupancyStats& s = occupancy.stats();
    result.points_used = s.points_used;
    result.points_non_finite = s.points_non_finite;
    result.points_ground = s.points_ground;
    result.occupied_voxels = s.occupied_voxels;
    if (s.points_non_finite > 0) {
      log().debug("fov_filter: ignored {} points with NaN/Inf coordinates", s.points_non_finite);
    }
  }

  const double half_fov_rad = 0.5 * options.horizontal_fov_deg * std::numbers::pi / 180.0;
  const bool limited_fov = options.horizontal_fov_deg < 360.0;
  const double voxel_m = options.voxel_size_m;
  const double voxel_half_diag = 0.5 * std::sqrt(3.0) * voxel_m;

  std::vector<std::size_t> accepted;
  accepted.reserve(n);
  for (const std::size_t i : order) {
    BoxVerdict& v = result.verdicts[i];
    const core::Box3D& sb = v.shrunken;

    // Step 3: range (and the horizontal FoV of a sector LiDAR).
    if (options.range) {
      bool in_range = v.distance_m <= options.range_m;
      if (in_range && limited_fov) {
        const double az = std::atan2(sb.y - origin.y(), sb.x - origin.x());
        in_range = std::abs(az) <= half_fov_rad;
      }
      if (!in_range) {
        v.verdict = Verdict::out_of_range;
        ++result.counts.out_of_range;
        continue;
      }
    }

    // Step 4: line of sight.
    if (options.line_of_sight) {
      const PreparedBox& target = shrunken[i];
      // The target's own points (unshrunken box + margin) do not occupy.
      const core::Box3D& ob = boxes[i];
      const double m = options.own_box_margin_m;
      const PreparedBox own(
          core::Box3D{ob.x, ob.y, ob.z, ob.l + 2 * m, ob.w + 2 * m, ob.h + 2 * m, ob.yaw});
      const auto blocks_voxel = [&](const VoxelKey& k) {
        const Eigen::Vector3d c((k.x + 0.5) * voxel_m, (k.y + 0.5) * voxel_m,
                                (k.z + 0.5) * voxel_m);
        if (!own.may_touch_sphere(c, voxel_half_diag)) return true;
        bool foreign = false;
        occupancy.for_each_point(k, [&](const Eigen::Vector3f& p) {
          if (!own.contains(p.cast<double>())) {
            foreign = true;
            return false;
          }
          return true;
        });
        return foreign;
      };

      std::array<Eigen::Vector3d, 9> goals;
      goals[0] = sb.center();  // the centre first: the ray most likely to get through
      const auto corners = sb.corners();
      std::copy(corners.begin(), corners.end(), goals.begin() + 1);

      bool visible = false;
      for (const Eigen::Vector3d& goal : goals) {
        ++v.rays_cast;
        const Eigen::Vector3d dir = goal - origin;
        const double length = dir.norm();
        // Where the ray enters the shrunken target: only what lies before that can hide it.
        double t_enter = 1.0;
        {
          double t0, t1;
          if (target.line_interval(origin, dir, &t0, &t1)) t_enter = std::clamp(t0, 0.0, 1.0);
        }
        bool blocked = false;
        if (use_boxes && t_enter > 0) {
          for (const std::size_t j : accepted) {
            const PreparedBox& blocker = shrunken[j];
            if (!blocker.may_touch_segment(origin, dir, t_enter)) continue;
            double t0, t1;
            if (!blocker.line_interval(origin, dir, &t0, &t1)) continue;
            // t0 < 0: the box is behind the sensor, or around it (the learner's own body, which
            // hides nothing).
            if (t0 < 0) continue;
            const double t_end = std::min(t1, t_enter);
            if ((t_end - t0) * length > kTouchM) {
              blocked = true;
              break;
            }
          }
          if (blocked) ++v.rays_blocked_box;
        }
        if (!blocked && use_points && t_enter > 0) {
          blocked = occupancy.first_blocking(origin, goal, t_enter, blocks_voxel);
          if (blocked) ++v.rays_blocked_point;
        }
        if (!blocked) {
          visible = true;
          break;
        }
      }
      if (!visible) {
        v.verdict = Verdict::not_visible;
        ++result.counts.not_visible;
        continue;
      }
    }

    // Step 5: non-occlusion against the accepted (closer) boxes, on the shrunken footprints.
    if (options.non_occlusion) {
      const PreparedBox& pi = shrunken[i];
      for (const std::size_t j : accepted) {
        const PreparedBox& pj = shrunken[j];
        const double dx = pi.center.x() - pj.center.x(), dy = pi.center.y() - pj.center.y();
        const double rr = pi.bev_radius + pj.bev_radius;
        if (dx * dx + dy * dy > rr * rr) continue;
        if (core::bev_intersection_area(v.shrunken, result.verdicts[j].shrunken) >
            options.min_overlap_m2) {
          v.overlaps_with = static_cast<std::int64_t>(j);
          break;
        }
      }
      if (v.overlaps_with >= 0) {
        v.verdict = Verdict::overlapping;
        ++result.counts.overlapping;
        continue;
      }
    }

    v.verdict = Verdict::kept;
    accepted.push_back(i);
  }

  result.kept = accepted;
  std::sort(result.kept.begin(), result.kept.end());
  result.counts.kept = result.kept.size();
  return result;
}

}  // namespace lde::labels
