#include "lde/core/iou.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <tuple>

#include "lde/core/error.hpp"

namespace lde::core {

namespace {

using Vec2 = Eigen::Vector2d;

double cross(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }

double polygon_area(std::span<const Vec2> p) {
  double s = 0;
  for (std::size_t i = 0, n = p.size(); i < n; ++i) s += cross(p[i], p[(i + 1) % n]);
  return 0.5 * s;
}

// Point where segment p→q crosses the line through a→b (caller ensures they straddle it).
Vec2 line_intersection(const Vec2& p, const Vec2& q, const Vec2& a, const Vec2& b) {
  const Vec2 r = q - p, s = b - a;
  const double denom = cross(r, s);
  if (denom == 0) return p;  // parallel: straddling is impossible, keep p
  const double t = cross(a - p, s) / denom;
  return p + std::clamp(t, 0.0, 1.0) * r;
}

struct Footprint {
  std::array<Vec2, 4> corners;
  Vec2 center;
  double radius;  // half diagonal: bounding circle for quick rejection
  double area;    // l·w
};

Footprint footprint(const Box3D& b) {
  return {b.bev_corners(), {b.x, b.y}, 0.5 * std::hypot(b.l, b.w), b.l * b.w};
}

double rect_intersection(const Footprint& a, const Footprint& b);

double footprint_intersection(const Footprint& a, const Footprint& b) {
  const double r = a.radius + b.radius;
  if ((a.center - b.center).squaredNorm() > r * r) return 0.0;
  if (!(a.area > 0) || !(b.area > 0)) return 0.0;  // degenerate (or NaN) boxes
  return rect_intersection(a, b);
}

double iou_from(double inter, double area_a, double area_b) {
  const double uni = area_a + area_b - inter;
  if (!(uni > 0)) return 0.0;
  return std::clamp(inter / uni, 0.0, 1.0);
}

double vertical_overlap(const Box3D& a, const Box3D& b) {
  const double lo = std::max(a.z - 0.5 * a.h, b.z - 0.5 * b.h);
  const double hi = std::min(a.z + 0.5 * a.h, b.z + 0.5 * b.h);
  return std::max(0.0, hi - lo);
}

}  // namespace

namespace {

// Sutherland–Hodgman clipping of convex `a` by every edge of convex counter-clockwise `b` (inside
// is to the left), into caller-provided buffers of capacity >= |a| + |b| (a convex polygon clipped
// by a half-plane gains at most one vertex). No allocation: this is the inner loop of IoU matrices
// and NMS.
double clip_area(std::span<const Vec2> a, std::span<const Vec2> b, Vec2* buf_in, Vec2* buf_out) {
  std::size_t n_out = a.size();
  std::copy(a.begin(), a.end(), buf_out);
  for (std::size_t e = 0, n = b.size(); e < n && n_out > 0; ++e) {
    const Vec2& ea = b[e];
    const Vec2& eb = b[(e + 1) % n];
    const Vec2 edge = eb - ea;
    std::swap(buf_in, buf_out);
    const std::size_t m = n_out;
    n_out = 0;
    for (std::size_t i = 0; i < m; ++i) {
      const Vec2& p = buf_in[i];
      const Vec2& q = buf_in[(i + 1) % m];
      const double sp = cross(edge, p - ea);
      const double sq = cross(edge, q - ea);
      if (sp >= 0) {
        buf_out[n_out++] = p;
        if (sq < 0) buf_out[n_out++] = line_intersection(p, q, ea, eb);
      } else if (sq >= 0) {
        buf_out[n_out++] = line_intersection(p, q, ea, eb);
      }
    }
  }
  if (n_out < 3) return 0.0;
  return std::max(0.0, polygon_area(std::span<const Vec2>(buf_out, n_out)));
}

// Intersection of two box footprints (both counter-clockwise rectangles of positive area).
double rect_intersection(const Footprint& a, const Footprint& b) {
  std::array<Vec2, 8> in, out;
  return clip_area(a.corners, b.corners, in.data(), out.data());
}

}  // namespace

double convex_intersection_area(std::span<const Vec2> a, std::span<const Vec2> b) {
  if (a.size() < 3 || b.size() < 3) return 0.0;
  if (!(std::abs(polygon_area(a)) > 0) || !(std::abs(polygon_area(b)) > 0)) return 0.0;
  const std::size_t cap = a.size() + b.size();
  if (cap <= 16) {
    std::array<Vec2, 16> in, out;
    return clip_area(a, b, in.data(), out.data());
  }
  std::vector<Vec2> in(cap), out(cap);
  return clip_area(a, b, in.data(), out.data());
}

double bev_intersection_area(const Box3D& a, const Box3D& b) {
  return footprint_intersection(footprint(a), footprint(b));
}

double bev_iou(const Box3D& a, const Box3D& b) {
  return iou_from(bev_intersection_area(a, b), a.bev_area(), b.bev_area());
}

double iou_3d(const Box3D& a, const Box3D& b) {
  const double dz = vertical_overlap(a, b);
  if (dz <= 0) return 0.0;
  return iou_from(bev_intersection_area(a, b) * dz, a.volume(), b.volume());
}

std::vector<double> bev_iou_matrix(std::span<const Box3D> a, std::span<const Box3D> b) {
  std::vector<Footprint> fb;
  fb.reserve(b.size());
  for (const auto& box : b) fb.push_back(footprint(box));
  std::vector<double> out(a.size() * b.size(), 0.0);
  for (std::size_t i = 0; i < a.size(); ++i) {
    const Footprint fa = footprint(a[i]);
    for (std::size_t j = 0; j < b.size(); ++j) {
      const double inter = footprint_intersection(fa, fb[j]);
      if (inter > 0) out[i * b.size() + j] = iou_from(inter, a[i].bev_area(), b[j].bev_area());
    }
  }
  return out;
}

std::vector<double> iou_3d_matrix(std::span<const Box3D> a, std::span<const Box3D> b) {
  std::vector<double> out(a.size() * b.size(), 0.0);
  for (std::size_t i = 0; i < a.size(); ++i)
    for (std::size_t j = 0; j < b.size(); ++j) out[i * b.size() + j] = iou_3d(a[i], b[j]);
  return out;
}

std::vector<std::size_t> rotated_nms(std::span<const Box3D> boxes, std::span<const float> scores,
                                     const NmsOptions& options) {
  if (boxes.size() != scores.size()) {
    throw Error("rotated_nms: " + std::to_string(boxes.size()) + " boxes but " +
                std::to_string(scores.size()) + " scores");
  }
  std::vector<std::size_t> order(boxes.size());
  std::iota(order.begin(), order.end(), 0);
  auto key = [&](std::size_t i) {
    const Box3D& b = boxes[i];
    return std::make_tuple(-scores[i], b.x, b.y, b.z, b.l, b.w, b.h, b.yaw);
  };
  std::sort(order.begin(), order.end(),
            [&](std::size_t a, std::size_t b) { return key(a) < key(b); });

  std::vector<Footprint> fp(boxes.size());
  for (std::size_t i = 0; i < boxes.size(); ++i) fp[i] = footprint(boxes[i]);

  std::vector<std::size_t> kept;
  std::vector<char> suppressed(boxes.size(), 0);
  for (std::size_t oi = 0; oi < order.size(); ++oi) {
    const std::size_t i = order[oi];
    if (suppressed[i]) continue;
    kept.push_back(i);
    if (options.max_output && kept.size() >= options.max_output) break;
    for (std::size_t oj = oi + 1; oj < order.size(); ++oj) {
      const std::size_t j = order[oj];
      if (suppressed[j]) continue;
      const double inter = footprint_intersection(fp[i], fp[j]);
      if (inter > 0 &&
          iou_from(inter, boxes[i].bev_area(), boxes[j].bev_area()) > options.iou_threshold) {
        suppressed[j] = 1;
      }
    }
  }
  return kept;
}

}  // namespace lde::core
