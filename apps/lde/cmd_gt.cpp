// lde gt: the learner's ground truth of a dataset split as detections JSON (docs/formats.md),
// with the visibility rule of docs/evaluation.md, for evaluating with other tools and for
// cross-checks.
#include <CLI/CLI.hpp>
#include <cstdio>

#include "command.hpp"
#include "data_args.hpp"
#include "lde/core/log.hpp"
#include "lde/data/evaluation.hpp"
#include "lde/data/open.hpp"
#include "lde/io/detections.hpp"

namespace {

struct GtArgs : lde::cli::DataArgs {
  GtArgs() { split = "test"; }
  int min_points = 1;  // docs/evaluation.md: >= 1 point in the learner's own scan
  std::string visible_to = "learner";
  std::string out;
};

lde::cli::Register reg{
    "gt", "Write the learner's ground truth of a dataset split as detections JSON",
    [](CLI::App& app) {
      auto a = std::make_shared<GtArgs>();
      lde::cli::add_data_options(app, *a);
      app.add_option("--min-points", a->min_points,
                     "An object counts with at least K LiDAR points (0: every object in range)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--visible-to", a->visible_to,
                     "Whose scan the points are counted in: learner (its own), any (any agent's, "
                     "as OpenCOOD)")
          ->capture_default_str()
          ->check(CLI::IsMember({"learner", "any"}));
      app.add_option("--out", a->out, "Output JSON file")->required();
      return [a] {
        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        lde::eval::GroundTruthOptions opt;
        opt.min_points = a->min_points;
        opt.visible_to = lde::eval::visible_to_from_string(a->visible_to);
        opt.range = dataset->info().bev_range;
        const auto indices = lde::core::split_indices(*dataset, a->split, a->limit);
        const auto set = lde::data::ground_truth_set(
            *dataset, indices, opt,
            {{"data", a->data}, {"split", a->split}, {"domain", dataset->info().domain}});
        lde::io::write_detections(set, a->out);
        std::size_t n = 0;
        for (const auto& f : set.frames) n += f.boxes.size();
        std::printf("wrote %zu ground-truth boxes in %zu frames to %s\n", n, set.frames.size(),
                    a->out.c_str());
        return 0;
      };
    }};

}  // namespace
