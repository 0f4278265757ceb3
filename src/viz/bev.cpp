#include "lde/viz/bev.hpp"

#include <cairo.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <system_error>

#include "lde/core/error.hpp"

namespace lde::viz {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct SurfaceDeleter {
  void operator()(cairo_surface_t* s) const { cairo_surface_destroy(s); }
};
struct ContextDeleter {
  void operator()(cairo_t* c) const { cairo_destroy(c); }
};

const Eigen::Vector3d kGtSeen{0.05, 0.65, 0.15};
const Eigen::Vector3d kGtUnseen{0.55, 0.55, 0.55};
const Eigen::Vector3d kPedestrian{0.85, 0.5, 0.0};
const Eigen::Vector3d kPrediction{0.9, 0.05, 0.05};

class Canvas {
 public:
  Canvas(const core::BevRange& r, const BevRenderOptions& o) : r_(r), o_(o) {
    width_ = static_cast<int>(std::ceil((r.x_max - r.x_min + 2 * o.margin_m) * o.pixels_per_m));
    map_height_ =
        static_cast<int>(std::ceil((r.y_max - r.y_min + 2 * o.margin_m) * o.pixels_per_m));
    height_ = map_height_ + std::max(0, o.legend_height_px);
    surface_.reset(cairo_image_surface_create(CAIRO_FORMAT_ARGB32, width_, height_));
    if (cairo_surface_status(surface_.get()) != CAIRO_STATUS_SUCCESS)
      throw Error(fmt::format("cairo: cannot create a {}×{} picture", width_, height_));
    cr_.reset(cairo_create(surface_.get()));
  }
  cairo_t* cr() const { return cr_.get(); }
  cairo_surface_t* surface() const { return surface_.get(); }
  int width() const { return width_; }
  int height() const { return height_; }
  int map_height() const { return map_height_; }
  /// Learner-frame metres to pixels (x right, y up).
  Eigen::Vector2d px(double x, double y) const {
    return {(x - r_.x_min + o_.margin_m) * o_.pixels_per_m,
            (r_.y_max + o_.margin_m - y) * o_.pixels_per_m};
  }
  Eigen::Vector2d px(const Eigen::Vector2d& p) const { return px(p.x(), p.y()); }
  double scale() const { return o_.pixels_per_m; }
  void colour(const Eigen::Vector3d& c, double alpha = 1.0) const {
    cairo_set_source_rgba(cr(), c.x(), c.y(), c.z(), alpha);
  }
  void polygon(const std::vector<Eigen::Vector2d>& pts) const {
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const Eigen::Vector2d q = px(pts[i]);
      if (i == 0)
        cairo_move_to(cr(), q.x(), q.y());
      else
        cairo_line_to(cr(), q.x(), q.y());
    }
    cairo_close_path(cr());
  }
  void box(const core::Box3D& b, const Eigen::Vector3d& c, double width, bool dashed) const {
    const auto corners = b.bev_corners();
    polygon({corners[0], corners[1], corners[2], corners[3]});
    colour(c);
    cairo_set_line_width(cr(), width);
    const double dash[] = {3.0, 2.5};
    cairo_set_dash(cr(), dash, dashed ? 2 : 0, 0);
    cairo_stroke(cr());
    // Heading: a line from the centre to the front edge.
    const Eigen::Vector2d c0 = px(b.x, b.y);
    const Eigen::Vector2d f = px(0.5 * (corners[0] + corners[3]));
    cairo_move_to(cr(), c0.x(), c0.y());
    cairo_line_to(cr(), f.x(), f.y());
    cairo_stroke(cr());
    cairo_set_dash(cr(), nullptr, 0, 0);
  }
  void text(double x, double y, const std::string& s, double size, const Eigen::Vector3d& c) const {
    cairo_select_font_face(cr(), "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr(), size);
    colour(c);
    cairo_move_to(cr(), x, y);
    cairo_show_text(cr(), s.c_str());
  }

 private:
  core::BevRange r_;
  BevRenderOptions o_;
  int width_ = 0, height_ = 0, map_height_ = 0;
  std::unique_ptr<cairo_surface_t, SurfaceDeleter> surface_;
  std::unique_ptr<cairo_t, ContextDeleter> cr_;
};

}  // namespace

Eigen::Vector3d agent_colour(int i) {
  static const Eigen::Vector3d kPalette[] = {
      {0.12, 0.35, 0.95}, {0.9, 0.45, 0.0},  {0.65, 0.15, 0.75}, {0.0, 0.65, 0.7},
      {0.85, 0.1, 0.5},   {0.45, 0.35, 0.2}, {0.3, 0.6, 0.1},    {0.2, 0.2, 0.2}};
  return kPalette[static_cast<std::size_t>(std::max(i, 0)) % std::size(kPalette)];
}

void render_bev_png(const BevScene& scene, const std::filesystem::path& out,
                    const BevRenderOptions& o) {
  if (!scene.frame || scene.frame->agents.empty())
    throw UsageError("render: the scene has no frame or no learner agent");
  if (!(o.pixels_per_m > 0) || o.pixels_per_m > 50)
    throw UsageError(
        fmt::format("render: pixels per metre must be in (0, 50] (got {})", o.pixels_per_m));
  const core::Frame& frame = *scene.frame;
  const Eigen::Isometry3d T_learner_from_world = frame.learner().T_world_from_sensor.inverse();
  Canvas cv(scene.range, o);
  cairo_t* cr = cv.cr();

  // Background, then the BEV range.
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_paint(cr);
  cairo_rectangle(cr, 0, 0, cv.width(), cv.map_height());
  cairo_clip(cr);
  {
    const Eigen::Vector2d a = cv.px(scene.range.x_min, scene.range.y_max);
    const Eigen::Vector2d b = cv.px(scene.range.x_max, scene.range.y_min);
    cairo_rectangle(cr, a.x(), a.y(), b.x() - a.x(), b.y() - a.y());
    cairo_set_source_rgb(cr, 0.97, 0.97, 0.97);
    cairo_fill(cr);
  }
  // Blocks (everything off the road), then building footprints.
  for (const auto& bl : scene.blocks_world) {
    std::vector<Eigen::Vector2d> local;
    for (const auto& p : bl)
      local.push_back((T_learner_from_world * Eigen::Vector3d(p.x(), p.y(), 0)).head<2>());
    cv.polygon(local);
    cairo_set_source_rgb(cr, 0.93, 0.92, 0.88);
    cairo_fill(cr);
  }
  for (const auto& fp : scene.footprints_world) {
    std::vector<Eigen::Vector2d> local;
    for (const auto& p : fp)
      local.push_back((T_learner_from_world * Eigen::Vector3d(p.x(), p.y(), 0)).head<2>());
    cv.polygon(local);
    cairo_set_source_rgb(cr, 0.86, 0.86, 0.89);
    cairo_fill_preserve(cr);
    cairo_set_source_rgb(cr, 0.62, 0.62, 0.66);
    cairo_set_line_width(cr, 0.8);
    cairo_stroke(cr);
  }
  {  // The learner's BEV range, on top of the town.
    const Eigen::Vector2d a = cv.px(scene.range.x_min, scene.range.y_max);
    const Eigen::Vector2d b = cv.px(scene.range.x_max, scene.range.y_min);
    cairo_rectangle(cr, a.x(), a.y(), b.x() - a.x(), b.y() - a.y());
    cairo_set_source_rgb(cr, 0.35, 0.35, 0.35);
    cairo_set_line_width(cr, 1.5);
    cairo_stroke(cr);
  }
  // Ranges of the agents (circle, or the sector of a fixed-FoV sensor).
  std::vector<Eigen::Isometry3d> T_learner_from_agent;
  for (const auto& a : frame.agents)
    T_learner_from_agent.push_back(T_learner_from_world * a.T_world_from_sensor);
  if (o.draw_ranges) {
    for (std::size_t i = 0; i < frame.agents.size(); ++i) {
      const auto& a = frame.agents[i];
      const Eigen::Vector2d c = cv.px(T_learner_from_agent[i].translation().head<2>());
      const double r = a.lidar.range_m * cv.scale();
      // Screen y is flipped: angles negate.
      const double yaw = core::yaw_of(T_learner_from_agent[i]);
      cairo_new_path(cr);
      if (a.lidar.horizontal_fov_deg < 359.0) {
        const double half = 0.5 * a.lidar.horizontal_fov_deg * kPi / 180.0;
        cairo_move_to(cr, c.x(), c.y());
        cairo_arc(cr, c.x(), c.y(), r, -yaw - half, -yaw + half);
        cairo_close_path(cr);
      } else {
        cairo_arc(cr, c.x(), c.y(), r, 0, 2 * kPi);
      }
      cv.colour(agent_colour(static_cast<int>(i)), 0.55);
      cairo_set_line_width(cr, 1.2);
      const double dash[] = {6.0, 4.0};
      cairo_set_dash(cr, dash, 2, 0);
      cairo_stroke(cr);
      cairo_set_dash(cr, nullptr, 0, 0);
    }
  }
  // Points: non-learner agents first so that the learner's own points stay on top.
  const double ps = o.point_size_px;
  for (int i = static_cast<int>(frame.agents.size()) - 1; i >= 0; --i) {
    const auto& a = frame.agents[i];
    const Eigen::Isometry3d& T = T_learner_from_agent[i];
    const Eigen::Isometry3d& Tw = a.T_world_from_sensor;
    const Eigen::Vector3d col = agent_colour(i);
    for (int pass = 0; pass < 2; ++pass) {  // 0: ground (faint), 1: above ground
      cv.colour(col, pass == 0 ? 0.12 : 0.7);
      for (std::size_t k = 0; k < a.cloud.size(); ++k) {
        const Eigen::Vector3d p = a.cloud.point(k).cast<double>();
        const bool ground = (Tw * p).z() < o.ground_z_m;
        if (ground != (pass == 0)) continue;
        const Eigen::Vector3d q = T * p;
        if (!scene.range.contains(q.x(), q.y()) &&
            (q.x() < scene.range.x_min - o.margin_m || q.x() > scene.range.x_max + o.margin_m ||
             q.y() < scene.range.y_min - o.margin_m || q.y() > scene.range.y_max + o.margin_m))
          continue;
        const Eigen::Vector2d s = cv.px(q.x(), q.y());
        cairo_rectangle(cr, s.x() - 0.5 * ps, s.y() - 0.5 * ps, ps, ps);
      }
      cairo_fill(cr);
    }
  }
  // Ground truth.
  for (const auto& ob : frame.objects) {
    const core::Box3D b = ob.box_world.transformed(T_learner_from_world);
    const bool learner = frame.learner_points(ob) > 0;
    bool any = false;
    for (auto n : ob.points_per_agent) any = any || n > 0;
    if (ob.cls == core::ObjectClass::pedestrian) {
      cv.box(b, kPedestrian, 1.2, !learner);
      continue;
    }
    cv.box(b, any ? kGtSeen : kGtUnseen, learner ? 2.0 : 1.4, !learner);
  }
  for (const auto& p : scene.predictions) cv.box(p.box, kPrediction, 1.6, false);
  // The agents: a triangle pointing along the heading, numbered.
  for (std::size_t i = 0; i < frame.agents.size(); ++i) {
    const Eigen::Isometry3d& T = T_learner_from_agent[i];
    const double yaw = core::yaw_of(T);
    const Eigen::Vector2d c = T.translation().head<2>();
    const Eigen::Vector2d f(std::cos(yaw), std::sin(yaw)), l(-std::sin(yaw), std::cos(yaw));
    cv.polygon({c + 3.0 * f, c - 1.8 * f + 1.6 * l, c - 1.8 * f - 1.6 * l});
    cv.colour(agent_colour(static_cast<int>(i)));
    cairo_fill_preserve(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_set_line_width(cr, 1.0);
    cairo_stroke(cr);
    const Eigen::Vector2d s = cv.px(c + 2.5 * l);
    const std::string label = i == 0 ? "learner"
                                     : (frame.agents[i].kind == core::AgentKind::infrastructure
                                            ? fmt::format("RSU {}", i)
                                            : fmt::format("CAV {}", i));
    cv.text(s.x(), s.y(), label, 12, {0, 0, 0});
  }

  // The legend strip below the map: title, line styles, agent colours, scale bar.
  const std::string title =
      o.title.empty() ? fmt::format("{} frame {}  ({} agents, {} objects)", frame.sequence,
                                    frame.index, frame.agents.size(), frame.objects.size())
                      : o.title;
  cairo_reset_clip(cr);
  const double top = cv.map_height();
  cairo_rectangle(cr, 0, top, cv.width(), cv.height() - top);
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_fill(cr);
  cairo_set_source_rgb(cr, 0.3, 0.3, 0.3);
  cairo_set_line_width(cr, 1.0);
  cairo_move_to(cr, 0, top + 0.5);
  cairo_line_to(cr, cv.width(), top + 0.5);
  cairo_stroke(cr);
  cv.text(10, top + 17, title, 13, {0, 0, 0});
  // Legend items flow left to right and wrap to the next row.
  double x = 10, y = top + 37;
  const auto place = [&](const std::string& s, double lead) {
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr, 11);
    cairo_text_extents_t ext;
    cairo_text_extents(cr, s.c_str(), &ext);
    const double w = lead + ext.x_advance + 14;
    if (x > 10 && x + w > cv.width() - 6) {
      x = 10;
      y += 17;
    }
    const double at = x;
    x += w;
    return at;
  };
  const auto legend_line = [&](const Eigen::Vector3d& c, bool dashed, const std::string& s) {
    const double at = place(s, 26);
    cv.colour(c);
    cairo_set_line_width(cr, 2.0);
    const double dash[] = {3.0, 2.5};
    cairo_set_dash(cr, dash, dashed ? 2 : 0, 0);
    cairo_move_to(cr, at, y - 4);
    cairo_line_to(cr, at + 22, y - 4);
    cairo_stroke(cr);
    cairo_set_dash(cr, nullptr, 0, 0);
    cv.text(at + 26, y, s, 11, {0, 0, 0});
  };
  legend_line(kGtSeen, false, "GT seen by learner");
  legend_line(kGtSeen, true, "GT seen only by others");
  legend_line(kGtUnseen, true, "GT seen by none");
  legend_line(kPedestrian, false, "pedestrian");
  legend_line({0.35, 0.35, 0.35}, false, "learner BEV range");
  if (!scene.predictions.empty()) legend_line(kPrediction, false, "prediction");
  for (std::size_t i = 0; i < frame.agents.size() && i < 8; ++i) {
    const std::string s =
        i == 0 ? "learner points"
               : fmt::format(
                     "{} {} points",
                     frame.agents[i].kind == core::AgentKind::infrastructure ? "RSU" : "CAV", i);
    const double at = place(s, 12);
    cv.colour(agent_colour(static_cast<int>(i)));
    cairo_rectangle(cr, at, y - 9, 9, 9);
    cairo_fill(cr);
    cv.text(at + 12, y, s, 11, {0, 0, 0});
  }
  {  // Scale bar, in the title row on the right.
    const double bar_m = 20.0;
    const double x0 = cv.width() - 20 - bar_m * cv.scale(), y0 = top + 16;
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_set_line_width(cr, 3.0);
    cairo_move_to(cr, x0, y0);
    cairo_line_to(cr, x0 + bar_m * cv.scale(), y0);
    cairo_stroke(cr);
    cv.text(x0 - 40, y0 + 4, "20 m", 12, {0, 0, 0});
  }

  cairo_surface_flush(cv.surface());
  std::filesystem::path tmp = out;
  tmp += ".tmp";
  if (cairo_surface_write_to_png(cv.surface(), tmp.c_str()) != CAIRO_STATUS_SUCCESS) {
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    throw IoError(out.string(), "cannot write the PNG");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, out, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    throw IoError(out.string(), "cannot rename the PNG into place: " + ec.message());
  }
}

}  // namespace lde::viz
