// lde detect: run a trained PointPillars on a dataset split and write detections JSON
// (include/lde/io/detections.hpp). Also installs the model predictor of `lde eval --model`.
#include <CLI/CLI.hpp>
#include <cstdio>

#include "../command.hpp"
#include "../predict_hook.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/io/detections.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/tensor.hpp"

namespace {

struct DetectArgs {
  std::string model;
  std::string data;
  std::string format;
  std::string split = "test";
  std::string out;
  std::size_t limit = 0;
  int threads = 0;
  std::string device = "cpu";
};

lde::cli::Register reg{
    "detect", "Run a trained PointPillars on a dataset split and write detections JSON",
    [](CLI::App& app) {
      auto a = std::make_shared<DetectArgs>();
      app.add_option("--model", a->model, "Checkpoint written by lde train")->required();
      app.add_option("--data", a->data, "Dataset: a directory or sim:PRESET[:SEED]")->required();
      app.add_option("--format", a->format, "Force a dataset reader; default: auto-detect");
      app.add_option("--split", a->split, "Split: train (= adaptation), val, test, all")->capture_default_str();
      app.add_option("--out", a->out, "Detections JSON to write")->required();
      app.add_option("--limit", a->limit, "Only the first N frames of the split (0: all)")->capture_default_str();
      app.add_option("--threads", a->threads, "LibTorch threads (0: all hardware threads)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--device", a->device, "cpu, cuda, cuda:N")->capture_default_str();
      return [a] {
        lde::nn::set_torch_threads(a->threads);
        const torch::Device device = lde::nn::parse_device(a->device);
        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        auto indices = dataset->split(a->split);
        if (a->limit > 0 && indices.size() > a->limit) indices.resize(a->limit);
        lde::nn::Detector detector = lde::nn::Detector::load(a->model, device);
        lde::io::DetectionSet set = lde::nn::detect_frames(detector, *dataset, indices);
        set.extra["detector"]["checkpoint"] = a->model;
        set.extra["data"] = a->data;
        set.extra["split"] = a->split;
        lde::io::write_detections(set, a->out);
        std::size_t n = 0;
        for (const auto& f : set.frames) n += f.boxes.size();
        std::printf("wrote %zu detections in %zu frames to %s\n", n, set.frames.size(), a->out.c_str());
        return 0;
      };
    }};

// `lde eval --model MODEL`: the same detector over the frames eval asks for.
const bool kPredictorInstalled = [] {
  lde::cli::model_predictor() = [](const lde::cli::PredictArgs& args) {
    lde::nn::set_torch_threads(0);
    lde::nn::Detector detector = lde::nn::Detector::load(args.model, torch::kCPU);
    lde::io::DetectionSet set = lde::nn::detect_frames(detector, *args.dataset, args.frames);
    set.extra["detector"]["checkpoint"] = args.model;
    return set;
  };
  return true;
}();

}  // namespace
