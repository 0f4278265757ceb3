#include "lde/nn/pillars.hpp"

#include <algorithm>
#include <cmath>
#include <thread>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"

namespace lde::nn {

BevGrid BevGrid::make(const core::BevRange& range, double res_m, int multiple) {
  if (!(res_m > 0) || !std::isfinite(res_m)) throw ConfigError("", "pillar.voxel_size_m", "must be > 0");
  if (!(range.x_max > range.x_min) || !(range.y_max > range.y_min)) {
    throw ConfigError("", "bev_range", "empty BEV range");
  }
  if (multiple < 1) multiple = 1;
  auto cells = [&](double extent) {
    int n = static_cast<int>(std::ceil(extent / res_m - 1e-6));
    n = std::max(n, 1);
    return (n + multiple - 1) / multiple * multiple;
  };
  BevGrid g;
  g.res_m = res_m;
  g.W = cells(range.x_max - range.x_min);
  g.H = cells(range.y_max - range.y_min);
  g.range = range;
  g.range.x_max = range.x_min + g.W * res_m;
  g.range.y_max = range.y_min + g.H * res_m;
  return g;
}

BevGrid BevGrid::downsampled(int stride) const {
  if (stride < 1 || H % stride != 0 || W % stride != 0) {
    throw UsageError("grid " + std::to_string(H) + "x" + std::to_string(W) +
                     " is not divisible by stride " + std::to_string(stride));
  }
  BevGrid g = *this;
  g.res_m = res_m * stride;
  g.H = H / stride;
  g.W = W / stride;
  return g;
}

BevGrid pillar_grid(const core::BevRange& range, const DetectorConfig& config) {
  return BevGrid::make(range, config.pillar.voxel_size_m, config.backbone.size_multiple());
}

namespace {

// Runs fn(begin, end) over [0, n) split into contiguous chunks on `threads` threads.
template <typename Fn>
void parallel_for(std::size_t n, int threads, std::size_t min_chunk, Fn&& fn) {
  const std::size_t max_threads = std::max<std::size_t>(1, n / std::max<std::size_t>(1, min_chunk));
  const std::size_t t = std::min<std::size_t>(static_cast<std::size_t>(threads), max_threads);
  if (t <= 1) {
    fn(std::size_t{0}, n);
    return;
  }
  std::vector<std::thread> pool;
  pool.reserve(t - 1);
  const std::size_t chunk = (n + t - 1) / t;
  for (std::size_t i = 1; i < t; ++i) {
    const std::size_t b = i * chunk, e = std::min(n, b + chunk);
    if (b >= e) break;
    pool.emplace_back([&fn, b, e] { fn(b, e); });
  }
  fn(std::size_t{0}, std::min(n, chunk));
  for (auto& th : pool) th.join();
}

constexpr std::int32_t kOutOfRange = -1;
constexpr std::int32_t kNonFinite = -2;
constexpr std::int32_t kDroppedPillar = -2;

}  // namespace

Pillars pillarize(std::span<const float> xyzi, const BevGrid& grid, const PillarOptions& options) {
  if (xyzi.size() % 4 != 0) {
    throw UsageError("pillarize: point buffer of " + std::to_string(xyzi.size()) +
                     " floats is not N×4");
  }
  if (grid.H <= 0 || grid.W <= 0) throw UsageError("pillarize: empty grid");
  const std::size_t n = xyzi.size() / 4;
  const int threads = options.threads > 0
                          ? options.threads
                          : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const double x0 = grid.range.x_min, y0 = grid.range.y_min, res = grid.res_m;
  const double z_min = options.z_min_m, z_max = options.z_max_m;
  const int H = grid.H, W = grid.W;

  // 1. The cell of every point (parallel).
  std::vector<std::int32_t> cell(n);
  parallel_for(n, threads, 16384, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      const float* p = &xyzi[4 * i];
      if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]) ||
          !std::isfinite(p[3])) {
        cell[i] = kNonFinite;
        continue;
      }
      const double fk = std::floor((p[0] - x0) / res);
      const double fj = std::floor((p[1] - y0) / res);
      if (fk < 0 || fk >= W || fj < 0 || fj >= H || p[2] < z_min || p[2] >= z_max) {
        cell[i] = kOutOfRange;
        continue;
      }
      cell[i] = static_cast<std::int32_t>(fj) * W + static_cast<std::int32_t>(fk);
    }
  });

  // 2. Pillars in order of their first point, capped (sequential: the order defines the result).
  Pillars out;
  out.grid = grid;
  PillarStats& st = out.stats;
  st.input_points = static_cast<std::int64_t>(n);
  std::vector<std::int32_t> slot(static_cast<std::size_t>(H) * W, -1);
  std::vector<std::int32_t> kept_pillar(n, -1);  // pillar of each kept point, -1 dropped
  const int max_pts = options.max_points_per_pillar;
  for (std::size_t i = 0; i < n; ++i) {
    const std::int32_t c = cell[i];
    if (c == kNonFinite) {
      ++st.non_finite;
      continue;
    }
    if (c == kOutOfRange) {
      ++st.out_of_range;
      continue;
    }
    std::int32_t p = slot[c];
    if (p == kDroppedPillar) {
      ++st.points_in_dropped_pillars;
      continue;
    }
    if (p < 0) {
      if (static_cast<std::int64_t>(out.pillar_points.size()) >= options.max_pillars) {
        slot[c] = kDroppedPillar;
        ++st.pillars_dropped;
        ++st.points_in_dropped_pillars;
        continue;
      }
      p = static_cast<std::int32_t>(out.pillar_points.size());
      slot[c] = p;
      out.pillar_points.push_back(0);
      out.pillar_cell.push_back(c / W);
      out.pillar_cell.push_back(c % W);
    }
    if (out.pillar_points[p] >= max_pts) {
      ++st.pillar_full;
      continue;
    }
    ++out.pillar_points[p];
    kept_pillar[i] = p;
  }

  // 3. Group the kept points by pillar, stable (input order within a pillar).
  const std::size_t P = out.pillar_points.size();
  std::vector<std::int64_t> offset(P + 1, 0);
  for (std::size_t p = 0; p < P; ++p) offset[p + 1] = offset[p] + out.pillar_points[p];
  const std::size_t kept = static_cast<std::size_t>(offset[P]);
  std::vector<std::uint32_t> order(kept);
  {
    std::vector<std::int64_t> fill(offset.begin(), offset.end() - 1);
    for (std::size_t i = 0; i < n; ++i) {
      if (kept_pillar[i] >= 0) order[fill[kept_pillar[i]]++] = static_cast<std::uint32_t>(i);
    }
  }
  out.point_pillar.resize(kept);
  out.point_features.resize(kept * kPointFeatures);

  // 4. Decorations, parallel over pillars.
  const double z_center = 0.5 * (z_min + z_max);
  parallel_for(P, threads, 1024, [&](std::size_t b, std::size_t e) {
    for (std::size_t p = b; p < e; ++p) {
      const std::int64_t s = offset[p], t = offset[p + 1];
      double sx = 0, sy = 0, sz = 0;
      for (std::int64_t q = s; q < t; ++q) {
        const float* pt = &xyzi[4 * static_cast<std::size_t>(order[q])];
        sx += pt[0];
        sy += pt[1];
        sz += pt[2];
      }
      const double cnt = static_cast<double>(t - s);
      const double mx = sx / cnt, my = sy / cnt, mz = sz / cnt;
      const double cx = grid.cell_center_x(out.pillar_cell[2 * p + 1]);
      const double cy = grid.cell_center_y(out.pillar_cell[2 * p]);
      for (std::int64_t q = s; q < t; ++q) {
        const float* pt = &xyzi[4 * static_cast<std::size_t>(order[q])];
        float* f = &out.point_features[static_cast<std::size_t>(q) * kPointFeatures];
        f[0] = pt[0];
        f[1] = pt[1];
        f[2] = pt[2];
        f[3] = pt[3];
        f[4] = static_cast<float>(pt[0] - mx);
        f[5] = static_cast<float>(pt[1] - my);
        f[6] = static_cast<float>(pt[2] - mz);
        f[7] = static_cast<float>(pt[0] - cx);
        f[8] = static_cast<float>(pt[1] - cy);
        f[9] = static_cast<float>(pt[2] - z_center);
        out.point_pillar[q] = static_cast<std::int32_t>(p);
      }
    }
  });

  if (st.pillars_dropped > 0 || st.pillar_full > 0 || st.non_finite > 0) {
    log().debug("pillarize: {} points, {} pillars kept; dropped {} pillars ({} points) over the cap "
                "of {}, {} points over {} per pillar, {} non-finite, {} out of range",
                n, P, st.pillars_dropped, st.points_in_dropped_pillars, options.max_pillars,
                st.pillar_full, max_pts, st.non_finite, st.out_of_range);
  }
  return out;
}

}  // namespace lde::nn
