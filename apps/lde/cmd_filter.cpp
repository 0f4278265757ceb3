// lde filter: the FoV-based pseudo-label filter (paper §IV-C, docs/fov_filter.md) over a
// labels file (detections JSON, learner frame), using each frame's learner cloud from --data.
// Writes the surviving labels (unshrunken, every extra key kept) and prints what each rule removed.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "command.hpp"
#include "data_args.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/data/label_filter.hpp"
#include "lde/data/open.hpp"
#include "lde/io/detections.hpp"
#include "lde/labels/fov_filter.hpp"

namespace {

struct FilterArgs : lde::cli::DataArgs {
  FilterArgs() { split = "train"; }  // the adaptation split (docs/simulator.md)
  std::string labels;
  std::string out;
  bool no_shrink = false, no_los = false, no_los_boxes = false, no_los_points = false;
  bool no_occlusion = false, no_range = false;
  lde::data::LabelFilterOptions opt;
};

int run(FilterArgs& a) {
  auto& o = a.opt.fov;
  o.shrink = !a.no_shrink;
  o.line_of_sight = !a.no_los;
  o.los_boxes = !a.no_los_boxes;
  o.los_points = !a.no_los_points;
  o.non_occlusion = !a.no_occlusion;
  o.range = !a.no_range;
  // Bad flag values fail before any work, named as the user typed them.
  if (!(a.opt.min_score >= 0.0 && a.opt.min_score <= 1.0)) {
    throw lde::ConfigError("", "--min-score", "must be in [0, 1], got " + std::to_string(a.opt.min_score));
  }
  if (a.opt.range_m && !(*a.opt.range_m > 0)) {
    throw lde::ConfigError("", "--range", "must be > 0 (m), got " + std::to_string(*a.opt.range_m));
  }
  lde::data::validate(a.opt);

  const lde::io::DetectionSet labels = lde::io::read_detections(a.labels);
  lde::data::OpenOptions open;
  open.format = a.format;
  const auto dataset = lde::data::open_dataset(a.data, open);
  const std::vector<std::size_t> indices = lde::core::split_indices(*dataset, a.split, a.limit);
  lde::log().info("lde filter: {} frames of labels from {} against {} frames of {} split {}, to {}",
                  labels.frames.size(), a.labels, indices.size(), a.data, a.split, a.out);

  lde::data::LabelFilterResult r =
      lde::data::filter_label_set(labels, *dataset, indices, a.opt, a.labels, a.data);
  r.labels.extra["fov_filter"]["split"] = a.split;
  lde::io::write_detections(r.labels, a.out);

  const auto& counts = r.counts;
  const auto pct = [&](std::size_t n) {
    return counts.input ? 100.0 * static_cast<double>(n) / static_cast<double>(counts.input) : 0.0;
  };
  if (a.opt.min_score > 0.0) {
    std::printf("dropped %zu labels with score < %g before filtering\n", r.below_min_score,
                a.opt.min_score);
  }
  std::printf("fov filter: %zu frames, %zu boxes in, %zu kept (%.1f%%)\n", r.frames_filtered,
              counts.input, counts.kept, pct(counts.kept));
  std::printf("removed  out of range: %zu (%.1f%%)%s\n", counts.out_of_range,
              pct(counts.out_of_range), o.range ? "" : "  [rule off]");
  std::printf("removed  not visible (line of sight): %zu (%.1f%%)%s\n", counts.not_visible,
              pct(counts.not_visible), o.line_of_sight ? "" : "  [rule off]");
  std::printf("removed  overlapping (non-occlusion): %zu (%.1f%%)%s\n", counts.overlapping,
              pct(counts.overlapping), o.non_occlusion ? "" : "  [rule off]");
  std::printf("rays blocked: %zu by closer accepted boxes, %zu by occupied voxels\n",
              r.rays_blocked_box, r.rays_blocked_point);
  if (r.points_non_finite > 0)
    std::printf("ignored %zu cloud points with NaN/Inf coordinates\n", r.points_non_finite);
  if (r.frames_without_labels > 0) {
    std::printf("%zu frames of split %s have no entry in %s (nothing written for them)\n",
                r.frames_without_labels, a.split.c_str(), a.labels.c_str());
  }
  if (r.frames_not_filtered > 0) {
    std::printf(
        "%zu frames of %s are not among the frames filtered (other split or --limit): dropped\n",
        r.frames_not_filtered, a.labels.c_str());
  }
  std::printf("wrote %zu labels in %zu frames to %s\n", counts.kept, r.labels.frames.size(),
              a.out.c_str());
  return 0;
}

lde::cli::Register reg{
    "filter", "FoV-based pseudo-label filter: keep the labels the learner can itself see",
    [](CLI::App& app) {
      auto a = std::make_shared<FilterArgs>();
      auto& o = a->opt.fov;
      app.add_option("--labels", a->labels,
                     "Labels: detections JSON in the learner frame (CP boxes)")
          ->required();
      lde::cli::DataHelp help;
      help.data = "Dataset with the learner's clouds: a directory or sim:PRESET[:SEED]";
      help.limit = "Filter only the first N frames of the split (0: all)";
      lde::cli::add_data_options(app, *a, help);
      app.add_option("--out", a->out, "Output: the filtered labels (detections JSON)")->required();
      app.add_flag("--no-shrink", a->no_shrink, "Ablation: no eq. (7) shrink (epsilon = 1)");
      app.add_flag("--no-los", a->no_los, "Ablation: no line-of-sight test");
      app.add_flag("--no-los-boxes", a->no_los_boxes,
                   "Ablation: closer accepted boxes do not block rays");
      app.add_flag("--no-los-points", a->no_los_points,
                   "Ablation: the learner's cloud does not block rays");
      app.add_flag("--no-occlusion", a->no_occlusion, "Ablation: no BEV non-occlusion test");
      app.add_flag("--no-range", a->no_range, "Ablation: no LiDAR range test");
      app.add_option("--min-score", a->opt.min_score,
                     "Drop labels with score below this before filtering (LDE: tau = 0.25; 0: keep all)")
          ->capture_default_str();
      app.add_option("--eps-max", o.eps.eps_max, "epsilon_max of eq. (7)")->capture_default_str();
      app.add_option("--eps-min", o.eps.eps_min, "epsilon_min of eq. (7)")->capture_default_str();
      app.add_option("--lambda", o.eps.lambda_per_m, "lambda of eq. (7), 1/m")
          ->capture_default_str();
      app.add_option("--voxel", o.voxel_size_m, "Occupancy voxel, m")->capture_default_str();
      app.add_option("--own-margin", o.own_box_margin_m,
                     "The target's own points: its unshrunken box grown by this, m")
          ->capture_default_str();
      app.add_option("--ground-clearance", o.ground_clearance_m,
                     "Points lower than this above the ground (mount height below the sensor) do "
                     "not occupy, m")
          ->capture_default_str();
      app.add_option("--beam-gap", o.beam_gap_deg,
                     "Beam-gap fill: a return occupies its voxel column over +-range*gap/2 "
                     "(degrees; 0 = off)")
          ->capture_default_str();
      app.add_flag(
          "--beam-gap-auto", a->opt.beam_gap_auto,
          "Beam-gap fill with the learner LiDAR's mean beam spacing (overrides --beam-gap)");
      app.add_option("--range", a->opt.range_m, "LiDAR range, m (default: the learner's LidarSpec)");
      return [a] { return run(*a); };
    }};

}  // namespace
