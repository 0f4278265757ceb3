// lde render: a bird's-eye-view picture of one frame (PNG): each agent's points in its own colour,
// ground truth green, predictions red, agents with their range, building footprints (for data made
// by the simulator: the town is rebuilt from the preset and seed recorded in dataset.yaml).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <optional>

#include "command.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/io/detections.hpp"
#include "lde/io/native.hpp"
#include "lde/sim/sim_dataset.hpp"
#include "lde/viz/bev.hpp"

namespace {

struct RenderArgs {
  std::string data;
  std::string format;
  std::size_t frame = 0;
  std::string split = "all";
  std::string pred;
  std::string out;
  double scale = 8.0;
  bool no_ranges = false;
  std::string title;
};

/// The simulator behind a dataset: itself, or the one recorded in a native dataset's attributes.
std::unique_ptr<lde::sim::SimDataset> simulator_of(const lde::core::Dataset& ds) {
  if (const auto* s = dynamic_cast<const lde::sim::SimDataset*>(&ds))
    return std::make_unique<lde::sim::SimDataset>(s->options());
  const auto* n = dynamic_cast<const lde::io::NativeDataset*>(&ds);
  if (!n) return nullptr;
  const auto& at = n->attributes();
  const auto get = [&](const std::string& k) -> std::string {
    const auto it = at.find(k);
    return it == at.end() ? "" : it->second;
  };
  if (get("generator") != "lde-sim") return nullptr;
  try {
    lde::sim::SimOptions o = lde::sim::default_options(get("preset"), std::stoull(get("seed")));
    o.sequences = std::stoi(get("sequences"));
    o.frames_per_sequence = std::stoi(get("frames_per_sequence"));
    return std::make_unique<lde::sim::SimDataset>(o);
  } catch (const std::exception& e) {
    throw lde::DataError((n->dir() / "dataset.yaml").string(), "attributes",
                         std::string("simulator attributes are incomplete: ") + e.what());
  }
}

lde::cli::Register reg{
    "render", "Draw a bird's-eye view of one frame (points per agent, GT, predictions) as PNG",
    [](CLI::App& app) {
      auto a = std::make_shared<RenderArgs>();
      app.add_option("data", a->data, "Dataset: a directory or sim:PRESET[:SEED]")->required();
      app.add_option("--format", a->format,
                     "Force a dataset reader (native, ...); default: auto-detect");
      app.add_option("--frame", a->frame, "Frame index within --split")->required();
      app.add_option("--split", a->split, "Split the index refers to: all, train, val, test")
          ->capture_default_str();
      app.add_option("--pred", a->pred, "Predictions JSON (docs/formats.md), drawn red");
      app.add_option("--out", a->out, "Output PNG")->required();
      app.add_option("--scale", a->scale, "Pixels per metre")->capture_default_str();
      app.add_flag("--no-ranges", a->no_ranges, "Do not draw the agents' LiDAR ranges");
      app.add_option("--title", a->title, "Title (default: sequence and frame)");
      return [a] {
        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        const auto indices = dataset->split(a->split);
        if (a->frame >= indices.size())
          throw lde::UsageError("--frame " + std::to_string(a->frame) +
                                " is out of range: split '" + a->split + "' has " +
                                std::to_string(indices.size()) + " frames");
        const lde::core::Frame frame = dataset->frame(indices[a->frame]);
        lde::viz::BevScene scene;
        scene.frame = &frame;
        scene.range = dataset->info().bev_range;
        if (const auto sim = simulator_of(*dataset)) {
          const std::string& name = frame.sequence;  // "seqNNNN"
          if (name.rfind("seq", 0) == 0) {
            const int s = std::stoi(name.substr(3));
            if (s >= 0 && s < sim->options().sequences) {
              const lde::sim::Town& town = sim->sequence(s)->town;
              for (const auto& b : town.buildings)
                scene.footprints_world.push_back(
                    {{b.x0, b.y0}, {b.x1, b.y0}, {b.x1, b.y1}, {b.x0, b.y1}});
              const double half = 0.5 * town.road_width_m;
              for (std::size_t k = 0; k + 1 < town.road_x.size(); ++k)
                for (std::size_t j = 0; j + 1 < town.road_y.size(); ++j) {
                  const double x0 = town.road_x[k] + half, x1 = town.road_x[k + 1] - half;
                  const double y0 = town.road_y[j] + half, y1 = town.road_y[j + 1] - half;
                  scene.blocks_world.push_back({{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}});
                }
            }
          }
        }
        std::size_t n_pred = 0;
        if (!a->pred.empty()) {
          const lde::io::DetectionSet set = lde::io::read_detections(a->pred);
          if (const auto* fd = set.find(frame.sequence, frame.index)) {
            for (const auto& d : fd->boxes) scene.predictions.push_back({d.box, d.score});
          } else {
            lde::log().warn("{}: no frame ({}, {}) in the predictions; drawing none", a->pred,
                            frame.sequence, frame.index);
          }
          n_pred = scene.predictions.size();
        }
        lde::viz::BevRenderOptions ro;
        ro.pixels_per_m = a->scale;
        ro.draw_ranges = !a->no_ranges;
        ro.title = a->title;
        lde::viz::render_bev_png(scene, a->out, ro);
        std::printf("wrote %s (%s frame %d: %zu agents, %zu objects, %zu predictions)\n",
                    a->out.c_str(), frame.sequence.c_str(), frame.index, frame.agents.size(),
                    frame.objects.size(), n_pred);
        return 0;
      };
    }};

}  // namespace
