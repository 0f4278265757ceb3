// lde info: what a dataset holds, per split — frames, points per agent, objects per frame, the
// vehicles in the learner's BEV range that the learner sees versus all agents together (the room
// collaborative perception has to help), mean object sizes.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "command.hpp"
#include "lde/core/error.hpp"
#include "lde/data/open.hpp"
#include "lde/sim/sim_dataset.hpp"
#include "lde/sim/summary.hpp"

namespace {

struct InfoArgs {
  std::string data;
  std::string format;
  std::vector<std::string> splits;  // default: every split of the dataset
  std::size_t max_frames = 0;
  std::uint32_t min_points = 1;
  bool json = false;
  int sim_sequences = 0;  // sim: specs only; 0 = the preset's default size
  int sim_frames = 0;
};

nlohmann::ordered_json to_json(const lde::sim::SplitSummary& s) {
  nlohmann::ordered_json j;
  j["frames"] = s.frames;
  j["sequences"] = s.sequences;
  j["agents_per_frame"] = s.agents_per_frame;
  j["points_per_scan"] = {{"learner", s.learner_points}, {"other_agents", s.other_points}};
  for (const auto& [k, v] : s.points_by_kind) j["points_per_scan"]["by_kind"][k] = v;
  j["objects_per_frame"] = {{"vehicle", s.vehicles_per_frame},
                            {"pedestrian", s.pedestrians_per_frame}};
  j["learner_range_vehicles_per_frame"] = {{"all", s.in_range},
                                           {"seen_by_learner", s.seen_by_learner},
                                           {"seen_by_any_agent", s.seen_by_any},
                                           {"learner_over_any", s.learner_over_any}};
  for (const auto& [k, z] : s.sizes)
    j["mean_size_m"][k] = {{"count", z.count}, {"l", z.mean_l},  {"w", z.mean_w}, {"h", z.mean_h},
                           {"sd_l", z.sd_l},   {"sd_w", z.sd_w}, {"sd_h", z.sd_h}};
  return j;
}

void print_text(const lde::sim::SplitSummary& s) {
  std::printf("[%s] %zu frames, %zu sequences, %.2f agents/frame\n", s.split.c_str(), s.frames,
              s.sequences, s.agents_per_frame);
  std::printf("  points per scan: learner %.0f, other agents %.0f", s.learner_points,
              s.other_points);
  for (const auto& [k, v] : s.points_by_kind) std::printf(", %s %.0f", k.c_str(), v);
  std::printf("\n  objects per frame: %.1f vehicles, %.1f pedestrians\n", s.vehicles_per_frame,
              s.pedestrians_per_frame);
  std::printf(
      "  vehicles in the learner's BEV range per frame: %.2f; seen by the learner %.2f, by any "
      "agent %.2f"
      " -> learner/any = %.3f\n",
      s.in_range, s.seen_by_learner, s.seen_by_any, s.learner_over_any);
  for (const auto& [k, z] : s.sizes)
    std::printf("  mean size %-10s (%5zu objects): l %.2f ± %.2f  w %.2f ± %.2f  h %.2f ± %.2f m\n",
                k.c_str(), z.count, z.mean_l, z.sd_l, z.mean_w, z.sd_w, z.mean_h, z.sd_h);
}

lde::cli::Register reg{
    "info",
    "Summarise a dataset per split (frames, points, objects, learner-vs-all visibility, sizes)",
    [](CLI::App& app) {
      auto a = std::make_shared<InfoArgs>();
      app.add_option("data", a->data, "Dataset: a directory or sim:PRESET[:SEED]")->required();
      app.add_option("--format", a->format,
                     "Force a dataset reader (native, ...); default: auto-detect");
      app.add_option("--split", a->splits,
                     "Splits to summarise (repeatable); default: all of them");
      app.add_option("--max-frames", a->max_frames,
                     "At most N evenly spaced frames per split (0: all)")
          ->capture_default_str();
      app.add_option("--min-points", a->min_points,
                     "An object is seen with at least K points (docs/evaluation.md)")
          ->capture_default_str()
          ->check(CLI::PositiveNumber);
      app.add_flag("--json", a->json, "Print JSON instead of text");
      app.add_option(
          "--sim-sequences", a->sim_sequences,
          "For a sim:PRESET[:SEED] spec: number of sequences (default: the preset's size)");
      app.add_option(
          "--sim-frames", a->sim_frames,
          "For a sim:PRESET[:SEED] spec: frames per sequence (default: the preset's size)");
      return [a] {
        lde::data::OpenOptions open;
        open.format = a->format;
        std::unique_ptr<lde::core::Dataset> dataset;
        if (a->sim_sequences != 0 || a->sim_frames != 0) {
          if (a->data.rfind("sim:", 0) != 0)
            throw lde::UsageError(
                "--sim-sequences / --sim-frames apply to sim:PRESET[:SEED] specs only");
          lde::sim::SimOptions o = lde::sim::parse_sim_spec(a->data);
          if (a->sim_sequences != 0) o.sequences = a->sim_sequences;
          if (a->sim_frames != 0) o.frames_per_sequence = a->sim_frames;
          dataset = std::make_unique<lde::sim::SimDataset>(o);  // validates the sizes
        } else {
          dataset = lde::data::open_dataset(a->data, open);
        }
        const auto info = dataset->info();
        const std::vector<std::string> splits =
            a->splits.empty() ? dataset->split_names() : a->splits;
        lde::sim::SummaryOptions so;
        so.max_frames = a->max_frames;
        so.min_points = a->min_points;
        nlohmann::ordered_json j;
        j["dataset"] = info.name;
        j["domain"] = info.domain;
        j["frames"] = dataset->size();
        j["bev_range"] = {info.bev_range.x_min, info.bev_range.x_max, info.bev_range.y_min,
                          info.bev_range.y_max};
        j["min_points"] = a->min_points;
        if (!a->json)
          std::printf(
              "%s (domain %s): %zu frames; learner BEV range x [%.1f, %.1f) y [%.1f, %.1f)\n",
              info.name.c_str(), info.domain.c_str(), dataset->size(), info.bev_range.x_min,
              info.bev_range.x_max, info.bev_range.y_min, info.bev_range.y_max);
        for (const auto& split : splits) {
          const lde::sim::SplitSummary s = lde::sim::summarize_split(*dataset, split, so);
          if (a->json)
            j["splits"][split] = to_json(s);
          else
            print_text(s);
        }
        if (a->json) std::printf("%s\n", j.dump(2).c_str());
        return 0;
      };
    }};

}  // namespace
