#pragma once
// Bird's-eye-view pictures of one frame with cairo (`lde render`): each agent's points in its own
// colour, ground truth green (solid: the learner sees it; dashed: only other agents do; grey: no
// one does), predictions red, agents with their LiDAR range, building footprints, a scale bar and
// a legend. Drawn in the learner's sensor frame, x to the right, y up.

#include <Eigen/Core>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"

namespace lde::viz {

struct BevRenderOptions {
  double pixels_per_m = 8.0;  // picture scale
  double margin_m = 6.0;      // drawn beyond the BEV range on every side
  double ground_z_m = 0.35;   // world z below which points are drawn faint (ground)
  double point_size_px = 1.6;
  bool draw_ranges = true;    // each agent's LiDAR range circle / sector
  std::string title;          // drawn in the legend strip; empty: sequence and frame
  int legend_height_px = 80;  // a strip below the map holds title, legend and scale bar
};

struct BevPrediction {
  core::Box3D box;  // learner sensor frame
  std::optional<double> score;
};

/// What one picture shows.
struct BevScene {
  const core::Frame* frame = nullptr;
  core::BevRange range;                                        // learner frame
  std::vector<std::vector<Eigen::Vector2d>> footprints_world;  // buildings, world frame
  std::vector<std::vector<Eigen::Vector2d>> blocks_world;      // kerbed blocks (sidewalks, lots)
  std::vector<BevPrediction> predictions;
};

/// Draws `scene` and writes a PNG to `out` (temporary file + rename). Throws UsageError for a
/// scene without a frame or learner, IoError when the file cannot be written.
void render_bev_png(const BevScene& scene, const std::filesystem::path& out,
                    const BevRenderOptions& options = {});

/// The colour of agent `i` (r, g, b in [0, 1]); agent 0 (the learner) is blue.
Eigen::Vector3d agent_colour(int i);

}  // namespace lde::viz
