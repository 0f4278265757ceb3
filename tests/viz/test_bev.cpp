// BEV pictures: size from range and scale, what is drawn where, errors leave no file behind.
#include <cairo.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "lde/core/error.hpp"
#include "lde/viz/bev.hpp"

namespace lde::viz {
namespace {

namespace fs = std::filesystem;

fs::path temp_dir() {
  const fs::path p = fs::temp_directory_path() / ("lde_test_viz_" + std::to_string(::getpid()));
  fs::create_directories(p);
  return p;
}

core::Frame scene_frame() {
  core::Frame f;
  f.sequence = "seq0003";
  f.index = 7;
  core::AgentFrame learner;
  learner.T_world_from_sensor = core::make_pose(100, 50, 1.9, 0, 0, 0.3);
  learner.lidar.range_m = 30;
  // A dense patch of points 10 m ahead, 1 m above the ground.
  for (int i = 0; i < 400; ++i)
    learner.cloud.push_back(10.0f + 0.01f * (i % 20), 0.01f * (i / 20), -0.9f, 0.5f);
  f.agents.push_back(learner);
  core::AgentFrame cav;
  cav.id = 1;
  cav.T_world_from_sensor = learner.T_world_from_sensor * core::make_pose(-20, 5, 0, 0, 0, 1.0);
  cav.lidar.range_m = 30;
  f.agents.push_back(cav);
  core::Object o;
  o.id = 4;
  o.type = "car";
  // A car 20 m to the learner's left, seen by the learner.
  o.box_world =
      core::Box3D{0, 20, 0.75, 4.4, 1.8, 1.5, 0.1}.transformed(learner.T_world_from_sensor);
  o.points_per_agent = {12, 0};
  f.objects.push_back(o);
  return f;
}

struct Picture {
  cairo_surface_t* s;
  explicit Picture(const fs::path& p) : s(cairo_image_surface_create_from_png(p.c_str())) {}
  ~Picture() { cairo_surface_destroy(s); }
  int width() const { return cairo_image_surface_get_width(s); }
  int height() const { return cairo_image_surface_get_height(s); }
  /// (r, g, b) at pixel (x, y), 0–255.
  std::array<int, 3> at(int x, int y) const {
    const unsigned char* d = cairo_image_surface_get_data(s);
    const int stride = cairo_image_surface_get_stride(s);
    const auto* px = reinterpret_cast<const std::uint32_t*>(d + y * stride) + x;
    return {static_cast<int>((*px >> 16) & 0xff), static_cast<int>((*px >> 8) & 0xff),
            static_cast<int>(*px & 0xff)};
  }
};

TEST(Bev, DrawsPointsBoxesAndPredictionsWhereTheyAre) {
  const fs::path dir = temp_dir();
  const core::Frame f = scene_frame();
  BevScene scene;
  scene.frame = &f;
  scene.range = {-30, 30, -25, 25};
  scene.predictions.push_back({core::Box3D{-15, -15, 0.8, 4.0, 2.0, 1.5, 0.0}, 0.9});
  BevRenderOptions o;
  o.pixels_per_m = 5;
  o.margin_m = 4;
  o.draw_ranges = false;
  render_bev_png(scene, dir / "a.png", o);
  ASSERT_TRUE(fs::exists(dir / "a.png"));
  EXPECT_FALSE(fs::exists(dir / "a.png.tmp"));
  const Picture pic(dir / "a.png");
  ASSERT_EQ(cairo_surface_status(pic.s), CAIRO_STATUS_SUCCESS);
  EXPECT_EQ(pic.width(), (60 + 8) * 5);
  EXPECT_EQ(pic.height(), (50 + 8) * 5 + o.legend_height_px);
  const auto px = [&](double x, double y) {
    return std::array<int, 2>{static_cast<int>((x + 30 + 4) * 5),
                              static_cast<int>((25 + 4 - y) * 5)};
  };
  // The learner's points at (10.1, 0.1): blue dominates.
  auto p = px(10.1, 0.1);
  auto c = pic.at(p[0], p[1]);
  EXPECT_GT(c[2], c[0] + 60) << c[0] << "," << c[1] << "," << c[2];
  // The GT box's left edge (y = 20 + 0.9 at x = 0, up to its small yaw): green.
  bool green = false;
  for (int dy = -3; dy <= 3 && !green; ++dy) {
    p = px(0.0, 20.9);
    c = pic.at(p[0], p[1] + dy);
    green = c[1] > c[0] + 60 && c[1] > c[2] + 60;
  }
  EXPECT_TRUE(green);
  // The prediction's rear edge at x = −17: red.
  bool red = false;
  for (int dx = -3; dx <= 3 && !red; ++dx) {
    p = px(-17.0, -15.0);
    c = pic.at(p[0] + dx, p[1]);
    red = c[0] > c[1] + 80 && c[0] > c[2] + 80;
  }
  EXPECT_TRUE(red);
  // Empty space stays light.
  p = px(25, -20);
  c = pic.at(p[0], p[1]);
  EXPECT_GT(c[0] + c[1] + c[2], 600);
  fs::remove_all(dir);
}

TEST(Bev, FootprintsAreInTheLearnerFrame) {
  const fs::path dir = temp_dir();
  const core::Frame f = scene_frame();
  BevScene scene;
  scene.frame = &f;
  scene.range = {-30, 30, -25, 25};
  // A building whose world footprint covers the learner's (−20, −10) in its own frame.
  const Eigen::Vector3d w = f.learner().T_world_from_sensor * Eigen::Vector3d(-20, -10, 0);
  scene.footprints_world.push_back({{w.x() - 3, w.y() - 3},
                                    {w.x() + 3, w.y() - 3},
                                    {w.x() + 3, w.y() + 3},
                                    {w.x() - 3, w.y() + 3}});
  BevRenderOptions o;
  o.pixels_per_m = 5;
  o.margin_m = 4;
  render_bev_png(scene, dir / "b.png", o);
  const Picture pic(dir / "b.png");
  const auto c = pic.at(static_cast<int>((-20 + 34) * 5), static_cast<int>((29 + 10) * 5));
  EXPECT_LT(c[0] + c[1] + c[2], 3 * 235);  // grey fill
  EXPECT_GT(c[0] + c[1] + c[2], 3 * 150);
  fs::remove_all(dir);
}

TEST(Bev, BadInputsThrowAndLeaveNothing) {
  const fs::path dir = temp_dir();
  BevScene empty;
  EXPECT_THROW(render_bev_png(empty, dir / "x.png"), UsageError);
  const core::Frame f = scene_frame();
  BevScene scene;
  scene.frame = &f;
  BevRenderOptions o;
  o.pixels_per_m = 0;
  EXPECT_THROW(render_bev_png(scene, dir / "x.png", o), UsageError);
  EXPECT_THROW(render_bev_png(scene, dir / "no_such_dir" / "x.png"), IoError);
  EXPECT_FALSE(fs::exists(dir / "x.png"));
  EXPECT_TRUE(fs::is_empty(dir));
  fs::remove_all(dir);
}

TEST(Bev, AgentColoursDiffer) {
  for (int i = 0; i < 6; ++i)
    for (int j = i + 1; j < 6; ++j) EXPECT_GT((agent_colour(i) - agent_colour(j)).norm(), 0.2);
  EXPECT_GT(agent_colour(0).z(), 0.8);  // the learner is blue
}

}  // namespace
}  // namespace lde::viz
