#include "lde/sim/world.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/sim/rng.hpp"

namespace lde::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Town layout constants (metres unless noted). Not in the preset table because they do not differ
// between domains.
constexpr double kCurbHeight = 0.15;     // sidewalks and blocks are raised by a curb
constexpr double kCrosswalk = 2.0;       // stop line distance beyond the crossing road's curb
constexpr double kGroundMargin = 400.0;  // ground plane beyond the road grid
constexpr double kLaneExtension = 60.0;  // moving lanes extend past the grid
constexpr double kTreeFromCurb = 1.2;
constexpr double kPoleFromCurb = 0.4;
constexpr double kPedLaneFromCurb[2] = {2.1, 3.0};  // two walking lanes, one per direction
constexpr double kParkFromCurb = 0.15;              // gap between a parked car and the curb
constexpr double kParkSlack = 0.6;                  // free length between parked cars (min)
constexpr double kParkedMaxWidth = 2.45;            // wider vehicles do not fit the parking strip
constexpr double kParkBlockMargin = 6.0;            // no parking this far past a stop line
constexpr double kOpenBlockProbability = 0.12;      // a block without buildings (plaza / park)
constexpr int kMaxQueue = 4;
constexpr double kSpeedMin = 7.0, kSpeedMax = 13.0;  // m/s per lane: 25–47 km/h urban traffic
constexpr double kLaneHeadingSdDeg = 1.0;  // lane keeping: heading off the lane direction (σ, °)
constexpr double kParkedHeadingSdDeg = 0.5;
constexpr double kMinGap = 4.0;              // m between moving vehicles in a lane (at least)
constexpr double kLearnerFromCentre = 80.0;  // the learner starts this close to the town centre
constexpr double kRsuAheadMin = 15.0, kRsuAheadMax = 60.0;  // dair: intersection ahead (m)
constexpr int kMaxAttempts = 25;

// Material reflectivities (905 nm, diffuse).
constexpr Material kAsphalt{0.12f, 0.0f};
constexpr Material kMarking{0.65f, 0.0f};
constexpr Material kConcrete{0.28f, 0.0f};
constexpr Material kBark{0.3f, 0.0f};
constexpr Material kPoleMetal{0.5f, 0.0f};
constexpr float kCrownReflectivity = 0.45f;
constexpr float kCrownPorosity = 0.35f;  // leaves let a third of the rays through

/// A point on a road: axis 0 = road along x at y = c, axis 1 = road along y at x = c.
Eigen::Vector2d on_road(int axis, double c, double s, double lateral) {
  return axis == 0 ? Eigen::Vector2d(s, c + lateral) : Eigen::Vector2d(c + lateral, s);
}
double heading(int axis, int dir) {
  return axis == 0 ? (dir > 0 ? 0.0 : -kPi) : (dir > 0 ? 0.5 * kPi : -0.5 * kPi);
}
/// Right-hand traffic: the signed lateral offset of the side a direction drives on.
double side_sign(int axis, int dir) { return axis == 0 ? -dir : dir; }
Eigen::Vector2d unit(int axis, int dir) {
  return axis == 0 ? Eigen::Vector2d(dir, 0) : Eigen::Vector2d(0, dir);
}

struct VehicleDraw {
  std::string type;
  double l, w, h;
};

VehicleDraw draw_vehicle(const Preset& p, Rng& rng) {
  double total = 0;
  for (const auto& t : p.vehicle_types) total += t.share;
  double u = rng.uniform() * total;
  const ActorType* type = &p.vehicle_types.back();
  for (const auto& t : p.vehicle_types) {
    if (u < t.share) {
      type = &t;
      break;
    }
    u -= t.share;
  }
  VehicleDraw d{type->name, rng.truncated_normal(type->length_m.mean, type->length_m.sd),
                rng.truncated_normal(type->width_m.mean, type->width_m.sd),
                rng.truncated_normal(type->height_m.mean, type->height_m.sd)};
  if (!p.type_by_length.empty()) {
    for (const auto& [bound, name] : p.type_by_length) {
      if (d.l < bound) {
        d.type = name;
        break;
      }
    }
  }
  return d;
}

double exponential(Rng& rng, double mean) { return -mean * std::log(1.0 - rng.uniform()); }

class Builder {
 public:
  Builder(const Preset& p, std::uint64_t seed, double duration)
      : p_(p), rng_(seed), duration_(duration) {
    half_road_ = p.lanes_per_direction * p.lane_width_m + p.parking_width_m;
    stop_dist_ = half_road_ + kCrosswalk;
  }

  void build_town(SequenceWorld& w) {
    Town& town = w.town;
    town.road_width_m = 2 * half_road_;
    town.sidewalk_width_m = p_.sidewalk_width_m;
    const auto grid = [&](std::vector<double>& roads) {
      double c = 0;
      roads.push_back(c);
      for (int k = 0; k < p_.blocks_per_side; ++k) {
        c += 2 * half_road_ + rng_.uniform(p_.block_min_m, p_.block_max_m);
        roads.push_back(c);
      }
      const double mid = 0.5 * (roads.front() + roads.back());
      for (double& r : roads) r -= mid;
    };
    grid(town.road_x);
    grid(town.road_y);
    town.x_min = town.road_x.front();
    town.x_max = town.road_x.back();
    town.y_min = town.road_y.front();
    town.y_max = town.road_y.back();

    TriangleMesh& m = w.static_mesh;
    const float g0x = static_cast<float>(town.x_min - kGroundMargin);
    const float g1x = static_cast<float>(town.x_max + kGroundMargin);
    const float g0y = static_cast<float>(town.y_min - kGroundMargin);
    const float g1y = static_cast<float>(town.y_max + kGroundMargin);
    m.vertices = {{g0x, g0y, 0}, {g1x, g0y, 0}, {g1x, g1y, 0}, {g0x, g1y, 0}};
    m.triangles = {{0, 1, 2}, {0, 2, 3}};
    m.materials = {kAsphalt, kAsphalt};
    add_markings(w);
    for (std::size_t k = 0; k + 1 < town.road_x.size(); ++k)
      for (std::size_t j = 0; j + 1 < town.road_y.size(); ++j)
        build_block(w, town.road_x[k] + half_road_, town.road_x[k + 1] - half_road_,
                    town.road_y[j] + half_road_, town.road_y[j + 1] - half_road_);
  }

  void copy_layout(const Builder& other) { sidewalks_ = other.sidewalks_; }

  /// Actors and agents; returns false when no valid agent set exists (the caller retries).
  bool build_actors(SequenceWorld& w) {
    w.actors.clear();
    w.agents.clear();
    next_id_ = 1;
    const Town& town = w.town;
    const int green = rng_.bernoulli(0.5) ? 0 : 1;
    const auto& green_roads = green == 0 ? town.road_y : town.road_x;  // roads along x sit at y
    const auto& red_roads = green == 0 ? town.road_x : town.road_y;
    const double lo_g = (green == 0 ? town.x_min : town.y_min) - kLaneExtension;
    const double hi_g = (green == 0 ? town.x_max : town.y_max) + kLaneExtension;

    // Moving traffic on the green roads: one speed per lane, so gaps never close.
    for (double c : green_roads) {
      for (int dir : {1, -1}) {
        for (int lane = 0; lane < p_.lanes_per_direction; ++lane) {
          const double speed = rng_.uniform(kSpeedMin, kSpeedMax);
          const double lateral = side_sign(green, dir) * (lane + 0.5) * p_.lane_width_m;
          const double spacing = 100.0 / p_.moving_per_100m_lane;
          double s = lo_g + rng_.uniform(0.0, spacing);
          while (s < hi_g) {
            VehicleDraw d = draw_vehicle(p_, rng_);
            const double centre = s + 0.5 * d.l;
            if (centre + 0.5 * d.l > hi_g) break;
            add_vehicle(w, d, Motion::moving, on_road(green, c, centre, lateral),
                        unit(green, dir) * speed,
                        heading(green, dir) + heading_jitter(kLaneHeadingSdDeg));
            s = centre + 0.5 * d.l + kMinGap + exponential(rng_, std::max(1.0, spacing - 8.5));
          }
        }
      }
    }
    // Queues at the red lights: on every red road, before every intersection, each lane.
    for (double c : red_roads) {
      for (std::size_t k = 0; k < green_roads.size(); ++k) {
        for (int dir : {1, -1}) {
          const double stop = green_roads[k] - dir * stop_dist_;
          // The previous intersection behind the queue bounds it.
          const bool has_prev = dir > 0 ? k > 0 : k + 1 < green_roads.size();
          const double prev =
              has_prev ? green_roads[dir > 0 ? k - 1 : k + 1] + dir * stop_dist_ : 0;
          for (int lane = 0; lane < p_.lanes_per_direction; ++lane) {
            const double lateral = side_sign(1 - green, dir) * (lane + 0.5) * p_.lane_width_m;
            const int n = std::min(kMaxQueue, rng_.poisson(p_.queue_mean));
            double front = stop - dir * rng_.uniform(0.3, 1.5);
            for (int q = 0; q < n; ++q) {
              VehicleDraw d = draw_vehicle(p_, rng_);
              const double rear = front - dir * d.l;
              if (has_prev && dir * (rear - prev) < 2.0) break;
              add_vehicle(w, d, Motion::queued,
                          on_road(1 - green, c, front - dir * 0.5 * d.l, lateral), {0, 0},
                          heading(1 - green, dir) + heading_jitter(kLaneHeadingSdDeg));
              front = rear - dir * rng_.uniform(1.5, 3.0);
            }
          }
        }
      }
    }
    // Parked cars along every curb, away from the intersections.
    for (int axis : {0, 1}) {
      const auto& roads = axis == 0 ? town.road_y : town.road_x;
      const auto& cross = axis == 0 ? town.road_x : town.road_y;
      for (double c : roads) {
        for (int dir : {1, -1}) {
          for (std::size_t k = 0; k + 1 < cross.size(); ++k) {
            const double a = cross[k] + stop_dist_ + kParkBlockMargin;
            const double b = cross[k + 1] - stop_dist_ - kParkBlockMargin;
            double s = a;
            while (s < b) {
              if (!rng_.bernoulli(p_.parked_probability)) {
                s += 6.0;
                continue;
              }
              VehicleDraw d = draw_vehicle(p_, rng_);
              for (int tries = 0; tries < 4 && (d.type == "bus" || d.w > kParkedMaxWidth); ++tries)
                d = draw_vehicle(p_, rng_);
              if (d.type == "bus" || d.w > kParkedMaxWidth) {
                s += 6.0;
                continue;
              }
              const double centre = s + 0.5 * kParkSlack + 0.5 * d.l;
              if (centre + 0.5 * d.l > b) break;
              const double lateral =
                  side_sign(axis, dir) * (half_road_ - kParkFromCurb - 0.5 * d.w);
              const double yaw = heading(axis, dir) + heading_jitter(kParkedHeadingSdDeg);
              add_vehicle(w, d, Motion::parked, on_road(axis, c, centre, lateral), {0, 0}, yaw);
              s = centre + 0.5 * d.l + 0.5 * kParkSlack + rng_.uniform(0.0, 1.0);
            }
          }
        }
      }
    }
    // Pedestrians walking on the sidewalks (one direction per walking lane, one speed per lane).
    for (const auto& side : sidewalks_) add_pedestrians(w, side);

    return choose_agents(w, green);
  }

 private:
  struct Sidewalk {
    int axis;     // runs along x (0) or y (1)
    double curb;  // the curb line coordinate (y for axis 0, x for axis 1)
    int inward;   // +1/−1: direction from the curb into the block
    double a, b;  // extent along the axis
  };

  double heading_jitter(double sd_deg) { return rng_.truncated_normal(0.0, sd_deg * kPi / 180.0); }

  void add_markings(SequenceWorld& w) {
    const Town& t = w.town;
    // Dashed lines between lanes and on the centre line: 3 m dash, 6 m gap, 0.15 m wide.
    for (int axis : {0, 1}) {
      const auto& roads = axis == 0 ? t.road_y : t.road_x;
      const auto& cross = axis == 0 ? t.road_x : t.road_y;
      for (double c : roads) {
        for (int k = -p_.lanes_per_direction + 1; k < p_.lanes_per_direction; ++k) {
          const double lat = k * p_.lane_width_m;
          for (std::size_t i = 0; i + 1 < cross.size(); ++i) {
            for (double s = cross[i] + stop_dist_; s + 3.0 < cross[i + 1] - stop_dist_; s += 9.0) {
              const Eigen::Vector2d p0 = on_road(axis, c, s, lat - 0.075);
              const Eigen::Vector2d p1 = on_road(axis, c, s + 3.0, lat + 0.075);
              w.static_mesh.append(make_box(static_cast<float>(std::min(p0.x(), p1.x())),
                                            static_cast<float>(std::max(p0.x(), p1.x())),
                                            static_cast<float>(std::min(p0.y(), p1.y())),
                                            static_cast<float>(std::max(p0.y(), p1.y())), 0.0f,
                                            0.01f, kMarking));
            }
          }
        }
      }
    }
  }

  void build_block(SequenceWorld& w, double x0, double x1, double y0, double y1) {
    TriangleMesh& m = w.static_mesh;
    m.append(make_box(static_cast<float>(x0), static_cast<float>(x1), static_cast<float>(y0),
                      static_cast<float>(y1), 0.0f, static_cast<float>(kCurbHeight), kConcrete));
    const double S = p_.sidewalk_width_m;
    sidewalks_.push_back({0, y0, +1, x0, x1});
    sidewalks_.push_back({0, y1, -1, x0, x1});
    sidewalks_.push_back({1, x0, +1, y0, y1});
    sidewalks_.push_back({1, x1, -1, y0, y1});
    for (int s = static_cast<int>(sidewalks_.size()) - 4; s < static_cast<int>(sidewalks_.size());
         ++s)
      add_street_furniture(w, sidewalks_[s]);

    // Lots: rows of buildings along the four edges, with gaps; some blocks are open.
    const double lx0 = x0 + S, lx1 = x1 - S, ly0 = y0 + S, ly1 = y1 - S;
    if (rng_.bernoulli(kOpenBlockProbability)) {
      const int n = rng_.uniform_int(3, 10);  // a park: scattered trees
      for (int i = 0; i < n; ++i)
        add_tree(w, {rng_.uniform(lx0 + 3, lx1 - 3), rng_.uniform(ly0 + 3, ly1 - 3)});
      return;
    }
    const double max_depth = std::min(20.0, 0.5 * std::min(lx1 - lx0, ly1 - ly0) - 1.0);
    // A row along an edge: `along` from a to b, depth measured inward from `edge`.
    const auto row = [&](int axis, double edge, int inward, double a, double b) {
      double used = 0;
      double s = a + rng_.uniform(0.0, 4.0);
      while (s + 8.0 < b) {
        const double width = std::min(b - s, rng_.uniform(8.0, 30.0));
        if (width < 8.0) break;
        const double setback = rng_.uniform(0.0, 2.0);
        const double depth = rng_.uniform(8.0, std::max(8.5, max_depth - setback));
        const double height =
            rng_.bernoulli(0.2) ? rng_.uniform(20.0, 40.0) : rng_.uniform(5.0, 18.0);
        const double e0 = edge + inward * setback, e1 = edge + inward * (setback + depth);
        Building bd{};
        if (axis == 0)
          bd = {s, s + width, std::min(e0, e1), std::max(e0, e1), height};
        else
          bd = {std::min(e0, e1), std::max(e0, e1), s, s + width, height};
        add_building(w, bd);
        used = std::max(used, setback + depth);
        s += width;
        if (rng_.bernoulli(p_.building_gap_probability)) s += rng_.uniform(3.0, 12.0);
      }
      return used;
    };
    const double used_south = row(0, ly0, +1, lx0, lx1);
    const double used_north = row(0, ly1, -1, lx0, lx1);
    const double a = ly0 + std::max(used_south, 0.0) + 1.0,
                 b = ly1 - std::max(used_north, 0.0) - 1.0;
    if (b - a > 10.0) {
      row(1, lx0, +1, a, b);
      row(1, lx1, -1, a, b);
    }
  }

  void add_building(SequenceWorld& w, const Building& b) {
    const float refl = static_cast<float>(rng_.uniform(0.2, 0.6));
    w.static_mesh.append(make_box(static_cast<float>(b.x0), static_cast<float>(b.x1),
                                  static_cast<float>(b.y0), static_cast<float>(b.y1), 0.0f,
                                  static_cast<float>(b.height_m), {refl, 0.0f}));
    w.town.buildings.push_back(b);
  }

  void add_tree(SequenceWorld& w, const Eigen::Vector2d& p) {
    const double trunk_r = rng_.uniform(0.15, 0.25);
    const double trunk_h = rng_.uniform(2.6, 3.6);
    const double crown_r = rng_.uniform(1.2, 1.8);
    const double crown_rz = crown_r * rng_.uniform(1.0, 1.4);
    const float base = static_cast<float>(kCurbHeight);
    w.static_mesh.append(make_cylinder(
        static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(trunk_r), base,
        base + static_cast<float>(trunk_h + 0.5 * crown_rz), 6, kBark));
    w.static_mesh.append(
        make_ellipsoid(Eigen::Vector3f(static_cast<float>(p.x()), static_cast<float>(p.y()),
                                       base + static_cast<float>(trunk_h + 0.8 * crown_rz)),
                       static_cast<float>(crown_r), static_cast<float>(crown_r),
                       static_cast<float>(crown_rz), {kCrownReflectivity, kCrownPorosity}));
    w.town.trees.emplace_back(p.x(), p.y(), crown_r);
  }

  void add_pole(SequenceWorld& w, const Eigen::Vector2d& p, const Eigen::Vector2d& toward_road) {
    const double h = rng_.uniform(6.0, 9.0);
    const float base = static_cast<float>(kCurbHeight);
    w.static_mesh.append(make_cylinder(static_cast<float>(p.x()), static_cast<float>(p.y()), 0.1f,
                                       base, base + static_cast<float>(h), 6, kPoleMetal));
    const Eigen::Vector2d q = p + 1.5 * toward_road;  // the lamp arm over the road
    w.static_mesh.append(make_box(static_cast<float>(std::min(p.x(), q.x()) - 0.08),
                                  static_cast<float>(std::max(p.x(), q.x()) + 0.08),
                                  static_cast<float>(std::min(p.y(), q.y()) - 0.08),
                                  static_cast<float>(std::max(p.y(), q.y()) + 0.08),
                                  base + static_cast<float>(h - 0.2), base + static_cast<float>(h),
                                  kPoleMetal));
    w.town.poles.push_back(p);
  }

  Eigen::Vector2d sidewalk_point(const Sidewalk& sw, double s, double from_curb) const {
    const double lat = sw.curb + sw.inward * from_curb;
    return sw.axis == 0 ? Eigen::Vector2d(s, lat) : Eigen::Vector2d(lat, s);
  }

  void add_street_furniture(SequenceWorld& w, const Sidewalk& sw) {
    const Eigen::Vector2d to_road =
        sw.axis == 0 ? Eigen::Vector2d(0, -sw.inward) : Eigen::Vector2d(-sw.inward, 0);
    for (double s = sw.a + 4.0 + rng_.uniform(0.0, 4.0); s < sw.b - 4.0;
         s += p_.tree_spacing_m * rng_.uniform(0.8, 1.2)) {
      if (rng_.bernoulli(0.25)) continue;
      add_tree(w, sidewalk_point(sw, s, kTreeFromCurb));
    }
    for (double s = sw.a + 2.0 + rng_.uniform(0.0, 10.0); s < sw.b - 2.0;
         s += p_.pole_spacing_m * rng_.uniform(0.8, 1.2)) {
      if (rng_.bernoulli(0.2)) continue;
      add_pole(w, sidewalk_point(sw, s, kPoleFromCurb), to_road);
    }
  }

  void add_pedestrians(SequenceWorld& w, const Sidewalk& sw) {
    for (int lane = 0; lane < 2; ++lane) {
      const int dir = lane == 0 ? 1 : -1;
      const double speed = rng_.uniform(1.0, 1.6);  // m/s walking
      const double travel = speed * duration_;
      const double a = sw.a + 1.0 + (dir < 0 ? travel : 0.0);
      const double b = sw.b - 1.0 - (dir > 0 ? travel : 0.0);
      if (b - a < 2.0) continue;
      const int n = rng_.poisson(0.5 * p_.pedestrians_per_100m * (sw.b - sw.a) / 100.0);
      std::vector<double> pos(n);
      for (double& s : pos) s = rng_.uniform(a, b);
      std::sort(pos.begin(), pos.end());
      double last = -1e9;
      for (double s : pos) {
        if (s - last < 1.5) continue;  // spacing; all walk at the lane's speed
        last = s;
        const ActorType& t = p_.pedestrian_type;
        Actor act;
        act.id = next_id_++;
        act.cls = core::ObjectClass::pedestrian;
        act.type = "pedestrian";
        act.motion = Motion::walking;
        act.l = rng_.truncated_normal(t.length_m.mean, t.length_m.sd);
        act.w = rng_.truncated_normal(t.width_m.mean, t.width_m.sd);
        act.h = rng_.truncated_normal(t.height_m.mean, t.height_m.sd);
        act.base_z = kCurbHeight;
        act.start = sidewalk_point(sw, s, kPedLaneFromCurb[lane]);
        act.velocity = unit(sw.axis, dir) * speed;
        act.yaw = heading(sw.axis, dir);
        act.mesh = std::make_shared<TriangleMesh>(make_pedestrian_mesh(
            static_cast<float>(act.l), static_cast<float>(act.w), static_cast<float>(act.h),
            static_cast<float>(rng_.uniform(0.2, 0.6))));
        w.actors.push_back(std::move(act));
      }
    }
  }

  void add_vehicle(SequenceWorld& w, const VehicleDraw& d, Motion motion, const Eigen::Vector2d& p,
                   const Eigen::Vector2d& v, double yaw) {
    Actor a;
    a.id = next_id_++;
    a.cls = core::ObjectClass::vehicle;
    a.type = d.type;
    a.motion = motion;
    a.l = d.l;
    a.w = d.w;
    a.h = d.h;
    a.start = p;
    a.velocity = v;
    a.yaw = core::normalize_angle(yaw);
    a.mesh = std::make_shared<TriangleMesh>(
        make_vehicle_mesh(d.type, static_cast<float>(d.l), static_cast<float>(d.w),
                          static_cast<float>(d.h), static_cast<float>(rng_.uniform(0.15, 0.9))));
    w.actors.push_back(std::move(a));
  }

  bool choose_agents(SequenceWorld& w, int green) {
    const Town& town = w.town;
    const auto& green_roads = green == 0 ? town.road_y : town.road_x;
    const auto& cross = green == 0 ? town.road_x : town.road_y;
    const double T = duration_;
    std::vector<int> learners;
    for (int i = 0; i < static_cast<int>(w.actors.size()); ++i) {
      const Actor& a = w.actors[i];
      if (a.motion != Motion::moving || a.type == "truck" || a.type == "bus") continue;
      if (a.start.norm() > kLearnerFromCentre) continue;
      if (p_.roadside_unit) {
        // dair: the learner approaches an intersection kRsuAheadMin–kRsuAheadMax ahead.
        const double s = green == 0 ? a.start.x() : a.start.y();
        const double v = green == 0 ? a.velocity.x() : a.velocity.y();
        const int dir = v > 0 ? 1 : -1;
        bool ok = false;
        for (double c : cross) {
          const double ahead = dir * (c - s);
          if (ahead > kRsuAheadMin && ahead < kRsuAheadMax) ok = true;
        }
        if (!ok) continue;
      }
      learners.push_back(i);
    }
    if (learners.empty()) return false;
    const int learner = learners[rng_.uniform_int(0, static_cast<int>(learners.size()) - 1)];
    const Actor& L = w.actors[learner];
    const auto pos = [](const Actor& a, double t) -> Eigen::Vector2d {
      return a.start + a.velocity * t;
    };

    AgentSpec ego;
    ego.kind = core::AgentKind::vehicle;
    ego.actor = learner;
    ego.lidar = p_.vehicle_lidar;
    w.agents.push_back(ego);

    const int n_cav = rng_.uniform_int(p_.min_cavs, p_.max_cavs);
    std::vector<int> cands;
    for (int i = 0; i < static_cast<int>(w.actors.size()); ++i) {
      const Actor& a = w.actors[i];
      if (i == learner || a.cls != core::ObjectClass::vehicle) continue;
      if (a.motion != Motion::moving && a.motion != Motion::queued) continue;
      // Straight-line motion: the distance is convex in t, so both ends bound it.
      if ((pos(a, 0) - pos(L, 0)).norm() > p_.cav_range_m) continue;
      if ((pos(a, T) - pos(L, T)).norm() > p_.cav_range_m) continue;
      cands.push_back(i);
    }
    if (static_cast<int>(cands.size()) < p_.min_cavs - 1) return false;
    for (int i = static_cast<int>(cands.size()) - 1; i > 0; --i)
      std::swap(cands[i], cands[rng_.uniform_int(0, i)]);
    for (int k = 0; k < n_cav - 1 && k < static_cast<int>(cands.size()); ++k) {
      AgentSpec cav;
      cav.kind = core::AgentKind::vehicle;
      cav.actor = cands[k];
      cav.lidar = p_.vehicle_lidar;
      w.agents.push_back(cav);
    }

    if (p_.roadside_unit) {
      // The intersection ahead of the learner; the RSU on one of its corners, looking in.
      const double s = green == 0 ? L.start.x() : L.start.y();
      const double v = green == 0 ? L.velocity.x() : L.velocity.y();
      const int dir = v > 0 ? 1 : -1;
      double best = 0;
      for (double c : cross) {
        const double ahead = dir * (c - s);
        if (ahead > kRsuAheadMin && ahead < kRsuAheadMax) best = c;
      }
      const double road_c = green == 0 ? L.start.y() : L.start.x();
      // Snap the learner's lateral position to the road centre line it drives on.
      double centre_line = road_c;
      double dmin = 1e9;
      for (double c : green_roads) {
        if (std::abs(c - road_c) < dmin) {
          dmin = std::abs(c - road_c);
          centre_line = c;
        }
      }
      const Eigen::Vector2d centre =
          green == 0 ? Eigen::Vector2d(best, centre_line) : Eigen::Vector2d(centre_line, best);
      const double sx = rng_.bernoulli(0.5) ? 1 : -1, sy = rng_.bernoulli(0.5) ? 1 : -1;
      const Eigen::Vector2d corner = centre + Eigen::Vector2d(sx, sy) * (half_road_ + 1.5);
      const double yaw =
          std::atan2(-sy, -sx) + rng_.uniform(-1.0, 1.0) * p_.rsu_yaw_jitter_deg * kPi / 180.0;
      AgentSpec rsu;
      rsu.kind = core::AgentKind::infrastructure;
      rsu.lidar = p_.rsu_lidar;
      rsu.rsu_pose =
          core::make_pose(corner.x(), corner.y(), p_.rsu_lidar.mount_height_m, 0, 0, yaw);
      w.agents.push_back(rsu);
      // Its pole, just behind the sensor and below it.
      const Eigen::Vector2d back = corner - 0.4 * Eigen::Vector2d(std::cos(yaw), std::sin(yaw));
      w.static_mesh.append(make_cylinder(static_cast<float>(back.x()), static_cast<float>(back.y()),
                                         0.15f, static_cast<float>(kCurbHeight),
                                         static_cast<float>(p_.rsu_lidar.mount_height_m - 0.4), 8,
                                         kPoleMetal));
      w.town.poles.push_back(back);
    }
    return true;
  }

  const Preset& p_;
  Rng rng_;
  double duration_;
  double half_road_ = 0, stop_dist_ = 0;
  int next_id_ = 1;
  std::vector<Sidewalk> sidewalks_;
};

}  // namespace

core::Box3D Actor::box(double t) const {
  const Eigen::Vector2d c = start + velocity * t;
  return core::Box3D{c.x(), c.y(), base_z + 0.5 * h, l, w, h, yaw}.normalized();
}

Eigen::Isometry3d Actor::pose(double t) const {
  const Eigen::Vector2d c = start + velocity * t;
  return core::make_pose(c.x(), c.y(), base_z + 0.5 * h, 0, 0, yaw);
}

Eigen::Isometry3d SequenceWorld::sensor_pose(int a, double t) const {
  const AgentSpec& ag = agents.at(a);
  if (ag.kind == core::AgentKind::infrastructure) return ag.rsu_pose;
  const Actor& act = actors.at(ag.actor);
  const Eigen::Vector2d c = act.start + act.velocity * t;
  return core::make_pose(c.x(), c.y(), act.base_z + ag.lidar.mount_height_m, 0, 0, act.yaw);
}

SequenceWorld generate_sequence(const Preset& preset, std::uint64_t seed, int sequence,
                                double duration_s) {
  SequenceWorld w;
  w.index = sequence;
  w.name = fmt::format("seq{:04d}", sequence);
  w.preset = &preset;
  w.seed =
      derive_seed({hash_string(preset.name.c_str()), seed, static_cast<std::uint64_t>(sequence)});
  Builder town_builder(preset, derive_seed({w.seed, 1}), duration_s);
  town_builder.build_town(w);
  const TriangleMesh town_mesh = w.static_mesh;
  const Town town = w.town;
  for (int attempt = 0; attempt < kMaxAttempts; ++attempt) {
    Builder b(preset, derive_seed({w.seed, 2, static_cast<std::uint64_t>(attempt)}), duration_s);
    w.static_mesh = town_mesh;  // the RSU pole is added per attempt
    w.town = town;
    b.copy_layout(town_builder);
    if (b.build_actors(w)) return w;
  }
  throw Error(fmt::format("simulator: no valid agent placement for preset {} seed {} sequence {}",
                          preset.name, seed, sequence));
}

}  // namespace lde::sim
