// lde train-cp: train the collaborative-perception model (docs/detector.md) on multi-agent frames,
// the ground truth in the learner's frame (by default what any agent sees), with random sparse keep
// masks (Where2comm). May start from a single-agent checkpoint (--init). Ctrl-C saves and exits.
#include "../command.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/nn/cp_train.hpp"
#include "train_options.hpp"

namespace {

struct TrainCpArgs : lde::cli::train::Args {
  std::string init;
  std::string visible_to = "any";
  lde::nn::CpTrainOptions cp;
};

lde::cli::Register reg{
    "train-cp",
    "Train the collaborative-perception model (shared encoder, projection, attention fusion, decoder)",
    [](CLI::App& app) {
      auto a = std::make_shared<TrainCpArgs>();
      lde::cli::train::add_options(app, *a, "Multi-agent dataset: a directory or sim:PRESET[:SEED]",
                                   "CP checkpoint");
      app.add_option("--init", a->init,
                     "Start from this checkpoint: single-agent (lde train; fresh fusion) or CP");
      app.add_option("--visible-to", a->visible_to,
                     "Ground truth: objects seen by the learner or by any agent")
          ->check(CLI::IsMember({"learner", "any"}))
          ->capture_default_str();
      app.add_option("--min-points", a->min_points, "Ground truth: at least K points in the scan(s)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--keep-min", a->cp.keep_min, "Keep fraction per CAV per step ~ U(min, max)")
          ->capture_default_str();
      app.add_option("--keep-max", a->cp.keep_max, "Upper end of the keep fraction")->capture_default_str();
      app.add_option("--random-cells", a->cp.random_cells_prob,
                     "Probability that a CAV keeps random cells instead of its most confident ones")
          ->capture_default_str();
      app.add_option("--heads", a->cp.fusion.heads, "Attention heads of a fresh fusion")->capture_default_str();
      app.add_option("--ffn-ratio", a->cp.fusion.ffn_ratio, "FFN width / channels of a fresh fusion")
          ->capture_default_str();
      return [a] {
        const lde::nn::DetectorConfig config = lde::cli::train::config(*a);
        a->cp.ground_truth.visible_to = lde::eval::visible_to_from_string(a->visible_to);
        a->cp.ground_truth.min_points = a->min_points;
        a->cp.limit = a->limit;
        lde::nn::validate(a->cp);
        const int threads = lde::nn::set_torch_threads(lde::cli::train::threads(*a));
        const torch::Device device = lde::nn::parse_device(a->device);
        if (a->resume && !a->init.empty()) throw lde::UsageError("--resume and --init exclude each other");

        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        lde::nn::CooperativeModel model{nullptr};
        if (!a->resume) model = lde::nn::initial_cp_model(a->init, config, a->cp.fusion);
        // For --log-level debug: the trainer's line (profile, limits, device, threads) starts the run.
        lde::log().debug("lde train-cp: {} split {}, profile {}, init {}, {} threads, device {}", a->data,
                        a->split, config.name,
                        a->resume ? "--resume " + a->out : a->init.empty() ? std::string("fresh") : a->init,
                        threads, device.str());

        return lde::cli::train::run(*a, config, lde::cli::train::run_options(*a, device), "CP checkpoint",
                                    [&](const lde::nn::TrainRunOptions& r) {
                                      return lde::nn::train_cp(*dataset, a->split, config, a->cp, r, model);
                                    });
      };
    }};

}  // namespace
