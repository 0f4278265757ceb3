// lde train: pretrain the learner's single-agent PointPillars on a dataset split
// (docs/detector.md): the learner's own cloud and its ground truth (docs/evaluation.md). Ctrl-C
// saves and exits cleanly.
#include "../command.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "train_options.hpp"

namespace {

lde::cli::Register reg{
    "train", "Train the learner's PointPillars detector on a dataset split (single agent)",
    [](CLI::App& app) {
      auto a = std::make_shared<lde::cli::train::Args>();
      lde::cli::train::add_options(app, *a, "Dataset: a directory or sim:PRESET[:SEED]", "Checkpoint");
      app.add_option("--min-points", a->min_points,
                     "Ground truth: objects with at least K points in the learner's scan")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      auto precise_bn = std::make_shared<std::size_t>(0);
      app.add_option("--precise-bn", *precise_bn,
                     "At the end (the epochs or --max-steps; not after --max-minutes or Ctrl-C), recompute "
                     "BatchNorm's statistics exactly over the first N "
                     "training frames, unaugmented (precise BN; a time-boxed run's running averages lag "
                     "its weights); 0: keep them")
          ->capture_default_str();
      return [a, precise_bn] {
        const lde::nn::DetectorConfig config = lde::cli::train::config(*a);
        const int threads = lde::nn::set_torch_threads(lde::cli::train::threads(*a));
        const torch::Device device = lde::nn::parse_device(a->device);

        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        lde::eval::GroundTruthOptions gt;
        gt.min_points = a->min_points;
        gt.range = dataset->info().bev_range;
        const lde::nn::DatasetSamples samples(*dataset, a->split, a->limit, gt);
        // For --log-level debug: the trainer's line (profile, limits, device, threads) starts the run.
        lde::log().debug("lde train: {} frames of {} split {}, profile {}, {} threads, device {}",
                        samples.size(), a->data, a->split, config.name, threads, device.str());

        lde::nn::TrainRunOptions run = lde::cli::train::run_options(*a, device);
        run.range = gt.range;
        run.precise_bn_samples = *precise_bn;
        return lde::cli::train::run(*a, config, run, "checkpoint", [&](const lde::nn::TrainRunOptions& r) {
          return lde::nn::train_detector(samples, config, r);
        });
      };
    }};

}  // namespace
