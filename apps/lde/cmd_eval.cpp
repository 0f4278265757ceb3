// lde eval: AP at BEV IoU 0.3/0.5/0.7, recall/precision, per distance band (docs/evaluation.md),
// of predictions (--pred, or --model run on --data) against ground truth (--gt, or --data with
// the visibility rule of docs/evaluation.md).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <fmt/format.h>
#include <optional>

#include "command.hpp"
#include "data_args.hpp"
#include "lde/comm/record.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/data/evaluation.hpp"
#include "lde/data/open.hpp"
#include "lde/eval/report.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/detections.hpp"
#include "predict_hook.hpp"

namespace {

struct EvalArgs : lde::cli::DataArgs {
  EvalArgs() { split = "test"; }
  std::string pred;
  std::string model;
  std::string gt;
  int min_points = 1;  // docs/evaluation.md
  std::string visible_to = "learner";
  bool per_frame_sort = false;  // docs/evaluation.md: global sort by default
  bool labels = false;          // --pred is a label set: recall/precision only (Table II)
  std::optional<double> score_threshold;
  std::string json_out;
};

using nlohmann::json;
using nlohmann::ordered_json;

int run(const EvalArgs& a) {
  if (a.pred.empty() == a.model.empty())
    throw lde::UsageError("give exactly one of --pred P.json and --model MODEL");
  if (a.gt.empty() == a.data.empty())
    throw lde::UsageError("give exactly one of --gt G.json and --data DIR");
  if (!a.model.empty() && a.data.empty())
    throw lde::UsageError("--model needs --data (the frames to run it on)");
  if (!a.model.empty() && !lde::cli::model_predictor()) {
    throw lde::UsageError(
        "--model: this lde was built without LibTorch (LDE_WITH_TORCH=OFF); "
        "run the detector elsewhere and pass --pred");
  }

  lde::log().info("lde eval: {} against the ground truth of {}{}",
                  a.pred.empty() ? "model " + a.model + " run on " + a.data + " split " + a.split
                                 : a.pred,
                  a.gt.empty() ? a.data + " split " + a.split : a.gt,
                  a.json_out.empty() ? "" : ", figures also to " + a.json_out);

  // Ground truth.
  lde::io::DetectionSet gt;
  std::string gt_source;
  std::optional<lde::core::BevRange> range;
  std::unique_ptr<lde::core::Dataset> dataset;
  std::vector<std::size_t> indices;
  ordered_json gt_protocol;
  if (!a.gt.empty()) {
    gt_source = a.gt;
    gt = lde::io::read_detections(a.gt);
    range = lde::data::recorded_range(gt, a.gt);
    gt_protocol["source"] = a.gt;
    if (gt.extra.contains("ground_truth")) {
      for (const auto& [k, v] : gt.extra["ground_truth"].items()) gt_protocol[k] = v;
    } else {
      gt_protocol["rule"] = "as given in the file";
    }
  } else {
    lde::data::OpenOptions open;
    open.format = a.format;
    dataset = lde::data::open_dataset(a.data, open);
    lde::eval::GroundTruthOptions opt;
    opt.min_points = a.min_points;
    opt.visible_to = lde::eval::visible_to_from_string(a.visible_to);
    opt.range = dataset->info().bev_range;
    range = opt.range;
    indices = lde::core::split_indices(*dataset, a.split, a.limit);
    gt_source = a.data + " (split " + a.split + ")";
    gt =
        lde::data::ground_truth_set(*dataset, indices, opt, {{"data", a.data}, {"split", a.split}});
    gt_protocol["source"] = a.data;
    for (const auto& [k, v] : gt.extra["ground_truth"].items()) gt_protocol[k] = v;
  }

  // Predictions.
  lde::io::DetectionSet pred;
  std::string pred_source;
  if (!a.pred.empty()) {
    pred_source = a.pred;
    pred = lde::io::read_detections(a.pred);
  } else {
    pred_source = "model " + a.model;
    pred = lde::cli::model_predictor()({a.model, dataset.get(), a.data, a.split, indices});
  }

  lde::data::PairingOptions pairing;
  pairing.range = range;
  pairing.scores_optional = a.labels;
  const lde::data::PairingResult paired =
      lde::data::pair_frames(pred, pred_source, gt, gt_source, pairing);
  const std::vector<lde::eval::EvalFrame>& frames = paired.frames;
  if (a.labels && a.score_threshold && !paired.scored) {
    throw lde::UsageError("--score-threshold: " + pred_source + " has labels without a score");
  }

  lde::eval::EvalOptions opt;
  opt.per_frame_sort = a.per_frame_sort;
  opt.score_threshold = a.score_threshold;
  lde::eval::validate(opt);
  lde::eval::EvalResult result;
  lde::eval::LabelQualityResult quality;
  if (a.labels) {
    quality = lde::eval::evaluate_labels(frames, a.score_threshold, paired.scored);
    std::fputs(lde::eval::format_label_quality(quality).c_str(), stdout);
  } else {
    result = lde::eval::evaluate(frames, opt);
    std::fputs(lde::eval::format_table(result).c_str(), stdout);
  }
  std::printf("ground truth: %s; predictions: %s\n", gt_source.c_str(), pred_source.c_str());
  if (paired.frames_without_predictions || paired.dropped_out_of_range ||
      paired.ignored_other_class) {
    std::printf(
        "%zu GT frames without a prediction entry (no detections); %zu predictions outside the "
        "BEV range dropped; %zu boxes of another class ignored\n",
        paired.frames_without_predictions, paired.dropped_out_of_range, paired.ignored_other_class);
  }

  // What went over the air, when the predictions come from `lde detect --cp-model --share P`.
  std::vector<json> records;
  for (const auto& f : pred.frames) {
    if (const auto it = f.extra.find("sharing"); it != f.extra.end()) records.push_back(*it);
  }
  const json sharing = lde::comm::summarize_records(records, pred_source);
  std::fputs(lde::comm::format_summary(sharing).c_str(), stdout);

  if (!a.json_out.empty()) {
    ordered_json protocol;
    protocol["class"] = pairing.cls;
    protocol["ground_truth"] = gt_protocol;
    protocol["bev_range"] =
        range ? ordered_json(lde::data::range_to_json(*range)) : ordered_json(nullptr);
    protocol["predictions_outside_range"] =
        range ? "dropped (centre outside bev_range)" : "kept (no range known)";
    ordered_json j = a.labels ? lde::eval::to_json(quality, protocol) : lde::eval::to_json(result, protocol);
    j["inputs"] = {{"pred", pred_source},
                   {"gt", gt_source},
                   {"frames_without_predictions", paired.frames_without_predictions},
                   {"dropped_out_of_range", paired.dropped_out_of_range},
                   {"ignored_other_class", paired.ignored_other_class}};
    if (!sharing.is_null()) j["sharing"] = sharing;
    lde::io::write_file_atomic(a.json_out, j.dump(1) + "\n");
    std::printf("wrote the figures to %s\n", a.json_out.c_str());
  }
  return 0;
}

lde::cli::Register reg{
    "eval",
    "AP@0.3/0.5/0.7, recall/precision and distance bands of predictions against ground truth",
    [](CLI::App& app) {
      auto a = std::make_shared<EvalArgs>();
      auto* pred = app.add_option("--pred", a->pred, "Predictions: detections JSON (with scores)");
      auto* model = app.add_option("--model", a->model,
                                   "Run this detector on --data instead of reading --pred");
      pred->excludes(model);
      auto* gt = app.add_option("--gt", a->gt, "Ground truth: detections JSON (e.g. from lde gt)");
      lde::cli::DataHelp help;
      help.data = "Take the ground truth from this dataset (dir or sim:PRESET[:SEED])";
      help.split = "Split of --data: train (= adaptation), val, test, all";
      help.limit = "With --data: only the first N frames of the split (0: all)";
      help.required = false;  // or --gt
      const lde::cli::DataOptions data = lde::cli::add_data_options(app, *a, help);
      gt->excludes(data.data);
      auto* k =
          app.add_option("--min-points", a->min_points,
                         "With --data: an object counts with >= K LiDAR points (0: all in range)")
              ->capture_default_str()
              ->check(CLI::NonNegativeNumber);
      auto* vis =
          app.add_option(
                 "--visible-to", a->visible_to,
                 "With --data: points counted in the learner's scan or in any agent's (OpenCOOD)")
              ->capture_default_str()
              ->check(CLI::IsMember({"learner", "any"}));
      for (auto* o : {data.format, data.split, k, vis, data.limit}) o->excludes(gt);
      app.add_flag("--per-frame-sort", a->per_frame_sort,
                   "Rank detections frame by frame as OpenCOOD's original eval_utils (default: "
                   "global sort)");
      app.add_option(
          "--score-threshold", a->score_threshold,
          "Recall/precision count only detections with score >= this (default: all; AP uses all)");
      app.add_flag("--labels", a->labels,
                   "--pred is a label set (pseudo labels; scores optional): recall/precision at "
                   "IoU 0.3/0.5 instead of AP (paper Table II)");
      app.add_option("--json", a->json_out, "Also write the figures as JSON");
      return [a] { return run(*a); };
    }};

}  // namespace
