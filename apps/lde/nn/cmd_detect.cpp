// lde detect: run a trained PointPillars (--model) or collaborative-perception model (--cp-model)
// on a dataset split and write detections JSON (include/lde/io/detections.hpp). With a CP model
// the CAVs share features through the planner (--share, --budget-ms; docs/sharing.md) and every
// frame records what went over the air; `--share late` fuses the single-agent detections instead.
// Also installs the model predictor of `lde eval --model`.
#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <limits>

#include "../command.hpp"
#include "../data_args.hpp"
#include "../predict_hook.hpp"
#include "lde/comm/packet.hpp"
#include "lde/comm/record.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/io/detections.hpp"
#include "lde/nn/cp_model.hpp"
#include "lde/nn/cp_sharing.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/tensor.hpp"

namespace {

struct DetectArgs : lde::cli::DataArgs {
  DetectArgs() { split = "test"; }
  std::string model;
  std::string cp_model;
  std::string share;
  std::string budget_ms = "300";
  int cell = 4;
  std::string wire_dtype = "fp32";
  std::uint64_t share_seed = 0;
  std::uint64_t fading_seed = 0;
  bool no_fading = false;
  bool count_requests = false;
  bool lp_bound = false;
  std::string out;
  int threads = 0;
  std::string device = "cpu";
};

double parse_budget(const std::string& s) {
  if (s == "inf" || s == "none") return std::numeric_limits<double>::infinity();
  std::size_t used = 0;
  double v = 0;
  try {
    v = std::stod(s, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != s.size() || !(v >= 0) || !std::isfinite(v)) {
    throw lde::UsageError("--budget-ms: '" + s + "' is not a latency in ms >= 0 or 'inf'");
  }
  return v;
}

std::size_t count_boxes(const lde::io::DetectionSet& set) {
  std::size_t n = 0;
  for (const auto& f : set.frames) n += f.boxes.size();
  return n;
}

lde::cli::Register reg{
    "detect", "Run a trained PointPillars or CP model on a dataset split and write detections JSON",
    [](CLI::App& app) {
      auto a = std::make_shared<DetectArgs>();
      app.add_option("--model", a->model, "Single-agent checkpoint written by lde train (also --share late)");
      app.add_option("--cp-model", a->cp_model, "CP checkpoint written by lde train-cp");
      app.add_option("--share", a->share,
                     "With --cp-model: all, greedy, random, where2comm, full; late (needs --model)")
          ->check(CLI::IsMember({"all", "greedy", "random", "where2comm", "full", "late"}));
      auto* budget = app.add_option("--budget-ms", a->budget_ms,
                                    "Latency budget T in ms for greedy/random/where2comm, or inf")
                         ->capture_default_str();
      std::vector<CLI::Option*> planner_options{budget};
      planner_options.push_back(app.add_option("--cell", a->cell, "Sharing cell edge a_h = a_w in output grids")
                                    ->capture_default_str()
                                    ->check(CLI::PositiveNumber));
      planner_options.push_back(app.add_option("--wire-dtype", a->wire_dtype, "Feature dtype on the wire: fp32, fp16")
                                    ->capture_default_str()
                                    ->check(CLI::IsMember({"fp32", "fp16"})));
      planner_options.push_back(
          app.add_option("--share-seed", a->share_seed, "Seed of the random policy")->capture_default_str());
      planner_options.push_back(
          app.add_option("--fading-seed", a->fading_seed, "Seed of the Rayleigh fading")->capture_default_str());
      planner_options.push_back(app.add_flag("--no-fading", a->no_fading, "|h|^2 = 1 instead of Rayleigh fading"));
      planner_options.push_back(app.add_flag("--count-requests", a->count_requests,
                                             "Charge the learner's request packets against the budget too"));
      planner_options.push_back(
          app.add_flag("--lp-bound", a->lp_bound,
                       "Record each frame's LP upper bound of problem (5): the planner's optimality gap"));
      lde::cli::add_data_options(app, *a);
      app.add_option("--out", a->out, "Detections JSON to write")->required();
      app.add_option("--threads", a->threads, "LibTorch threads (0: all hardware threads)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--device", a->device, "cpu, cuda, cuda:N")->capture_default_str();
      return [a, planner_options, budget] {
        const bool late = a->share == "late";
        const bool planned = a->share == "greedy" || a->share == "random" || a->share == "where2comm" ||
                             a->share == "full";
        for (const CLI::Option* opt : planner_options) {
          // Sharing options without the planner would be silently ignored.
          if (opt->count() > 0 && !planned) {
            throw lde::UsageError(opt->get_name() + " applies to --share greedy, random, where2comm or full only");
          }
        }
        if (a->share == "full" && budget->count() > 0) {
          throw lde::UsageError("--budget-ms: --share full has no budget (T = inf)");
        }
        if (late && (a->model.empty() || !a->cp_model.empty())) {
          throw lde::UsageError("--share late takes --model (the single-agent detector), not --cp-model");
        }
        if (!late && a->model.empty() == a->cp_model.empty()) {
          throw lde::UsageError("give exactly one of --model and --cp-model");
        }
        if (!a->share.empty() && !late && a->cp_model.empty()) {
          throw lde::UsageError("--share " + a->share + " needs --cp-model");
        }
        const int threads = lde::nn::set_torch_threads(a->threads);
        const torch::Device device = lde::nn::parse_device(a->device);
        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        const auto indices = lde::core::split_indices(*dataset, a->split, a->limit);
        const std::string what =
            late ? "late fusion of " + a->model
            : !a->model.empty()
                ? a->model
                : a->cp_model + " (sharing " + (a->share.empty() ? std::string("all") : a->share) +
                      (planned && a->share != "full" ? ", T = " + a->budget_ms + " ms" : "") + ")";
        lde::log().info("lde detect: {} on {} frames of {} split {}, {} threads, device {}, to {}", what,
                        indices.size(), a->data, a->split, threads, device.str(), a->out);

        lde::io::DetectionSet set;
        if (late) {
          lde::nn::Detector detector = lde::nn::Detector::load(a->model, device);
          set = lde::nn::detect_frames_late(detector, *dataset, indices);
          set.extra["detector"]["checkpoint"] = a->model;
        } else if (!a->model.empty()) {
          lde::nn::Detector detector = lde::nn::Detector::load(a->model, device);
          set = lde::nn::detect_frames(detector, *dataset, indices);
          set.extra["detector"]["checkpoint"] = a->model;
        } else {
          lde::nn::CpDetector detector = lde::nn::CpDetector::load(a->cp_model, device);
          const std::string share = a->share.empty() ? "all" : a->share;
          if (share == "all") {
            set = lde::nn::detect_frames_cp(detector, *dataset, indices);
          } else {
            lde::comm::SharingOptions so;
            so.policy = share;
            so.budget_ms = share == "full" ? std::numeric_limits<double>::infinity() : parse_budget(a->budget_ms);
            so.cell_h = so.cell_w = a->cell;
            so.dtype = lde::comm::feature_dtype_from_string(a->wire_dtype);
            so.seed = a->share_seed;
            so.count_requests_in_budget = a->count_requests;
            lde::comm::ChannelOptions co;
            co.seed = a->fading_seed;
            co.rayleigh_fading = !a->no_fading;
            lde::nn::FeatureSharing sharing(so, co, a->lp_bound);
            set = lde::nn::detect_frames_cp(detector, *dataset, indices, sharing);
            std::vector<nlohmann::json> records;
            for (const auto& f : set.frames) records.push_back(f.extra.at("sharing"));
            const nlohmann::json sum = lde::comm::summarize_records(records, a->out);
            std::fputs(lde::comm::format_summary(sum).c_str(), stdout);
          }
          set.extra["detector"]["checkpoint"] = a->cp_model;
        }
        set.extra["data"] = a->data;
        set.extra["split"] = a->split;
        lde::io::write_detections(set, a->out);
        std::printf("wrote %zu detections in %zu frames to %s\n", count_boxes(set), set.frames.size(),
                    a->out.c_str());
        return 0;
      };
    }};

// `lde eval --model MODEL`: the same detector over the frames eval asks for.
const bool kPredictorInstalled = [] {
  lde::cli::model_predictor() = [](const lde::cli::PredictArgs& args) {
    lde::nn::set_torch_threads(0);
    lde::io::DetectionSet set;
    if (lde::nn::checkpoint_kind(args.model) == "lde-cp") {  // a CP model: every agent shares all
      lde::nn::CpDetector detector = lde::nn::CpDetector::load(args.model, torch::kCPU);
      set = lde::nn::detect_frames_cp(detector, *args.dataset, args.frames);
    } else {
      lde::nn::Detector detector = lde::nn::Detector::load(args.model, torch::kCPU);
      set = lde::nn::detect_frames(detector, *args.dataset, args.frames);
    }
    set.extra["detector"]["checkpoint"] = args.model;
    return set;
  };
  return true;
}();

}  // namespace
