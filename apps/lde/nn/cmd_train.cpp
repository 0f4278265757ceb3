// lde train: pretrain the learner's single-agent PointPillars on a dataset split (DESIGN §6): the
// learner's own cloud and its ground truth (DESIGN §11 rule). Ctrl-C saves and exits cleanly.
#include <CLI/CLI.hpp>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <optional>

#include "../command.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/train.hpp"

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_sigint(int) { g_stop.store(true); }

struct TrainArgs {
  std::string data;
  std::string format;
  std::string profile = "quick";
  std::string split = "train";
  int epochs = 0;
  std::string out;
  std::size_t limit = 0;
  int threads = 0;
  std::string device = "cpu";
  bool resume = false;
  bool no_augment = false;
  std::optional<unsigned long long> seed;
  std::optional<int> batch_size;
  int min_points = 1;
  double max_minutes = 0;
};

lde::cli::Register reg{
    "train", "Train the learner's PointPillars detector on a dataset split (single agent)",
    [](CLI::App& app) {
      auto a = std::make_shared<TrainArgs>();
      app.add_option("--data", a->data, "Dataset: a directory or sim:PRESET[:SEED]")->required();
      app.add_option("--format", a->format, "Force a dataset reader; default: auto-detect");
      app.add_option("--profile", a->profile, "Detector profile: tiny, quick, paper, or a .yaml file")
          ->capture_default_str();
      app.add_option("--split", a->split, "Training split")->capture_default_str();
      app.add_option("--epochs", a->epochs, "Total epochs (a resumed run counts the earlier ones)")
          ->required()
          ->check(CLI::PositiveNumber);
      app.add_option("--out", a->out, "Checkpoint to write (atomically, during and after training)")
          ->required();
      app.add_option("--limit", a->limit, "Use only the first N frames of the split (0: all)")
          ->capture_default_str();
      app.add_option("--threads", a->threads, "LibTorch and pillarization threads (0: all hardware threads)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--device", a->device, "cpu, cuda, cuda:N")->capture_default_str();
      app.add_flag("--resume", a->resume, "Continue from the checkpoint at --out");
      app.add_flag("--no-augment", a->no_augment, "Switch off flip/rotation/scaling augmentation");
      app.add_option("--seed", a->seed, "Override the profile's train.seed");
      app.add_option("--batch-size", a->batch_size, "Override the profile's train.batch_size");
      app.add_option("--max-minutes", a->max_minutes,
                     "Stop (with a checkpoint) after this much wall time; 0: no limit")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--min-points", a->min_points,
                     "Ground truth: objects with at least K points in the learner's scan")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      return [a] {
        lde::nn::DetectorConfig config = lde::nn::load_profile(a->profile);
        if (a->no_augment) config.train.augment.enabled = false;
        if (a->seed) config.train.seed = *a->seed;
        if (a->batch_size) config.train.batch_size = *a->batch_size;
        config.pillar.threads = a->threads;
        lde::nn::validate(config, "--profile " + a->profile + " with flags");
        const int threads = lde::nn::set_torch_threads(a->threads);
        const torch::Device device = lde::nn::parse_device(a->device);

        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        lde::eval::GroundTruthOptions gt;
        gt.min_points = a->min_points;
        gt.range = dataset->info().bev_range;
        const lde::nn::DatasetSamples samples(*dataset, a->split, a->limit, gt);
        lde::log().info("lde train: {} frames of {} split {}, profile {}, {} threads, device {}",
                        samples.size(), a->data, a->split, config.name, threads, device.str());

        lde::nn::TrainRunOptions run;
        run.epochs = a->epochs;
        run.out = a->out;
        run.resume = a->resume;
        run.device = device;
        run.range = gt.range;
        run.stop = &g_stop;
        run.max_seconds = a->max_minutes * 60.0;
        g_stop.store(false);
        auto previous = std::signal(SIGINT, on_sigint);
        lde::nn::TrainResult result;
        try {
          result = lde::nn::train_detector(samples, config, run);
        } catch (...) {
          std::signal(SIGINT, previous);
          throw;
        }
        std::signal(SIGINT, previous);
        // The config that produced the checkpoint, beside it (it is inside the checkpoint too).
        lde::io::write_file_atomic(a->out + ".yaml", lde::nn::to_yaml(config));
        std::printf("%s after epoch %lld, step %lld (last loss %.4f, %.1f s); checkpoint %s\n",
                    result.interrupted ? "stopped" : "trained",
                    static_cast<long long>(result.state.epoch), static_cast<long long>(result.state.step),
                    result.state.last_loss, result.seconds, a->out.c_str());
        return g_stop.load() ? 130 : 0;
      };
    }};

}  // namespace
