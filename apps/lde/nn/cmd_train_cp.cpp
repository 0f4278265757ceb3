// lde train-cp: train the collaborative-perception model (DESIGN §7) on multi-agent frames, the
// ground truth in the learner's frame (by default what any agent sees), with random sparse keep
// masks (Where2comm). May start from a single-agent checkpoint (--init). Ctrl-C saves and exits.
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
#include "lde/nn/cp_train.hpp"
#include "lde/nn/tensor.hpp"

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_sigint_cp(int) { g_stop.store(true); }

struct TrainCpArgs {
  std::string data;
  std::string format;
  std::string profile = "quick";
  std::string split = "train";
  int epochs = 0;
  std::string init;
  std::string out;
  std::size_t limit = 0;
  int threads = 0;
  std::string device = "cpu";
  bool resume = false;
  bool no_augment = false;
  std::optional<unsigned long long> seed;
  std::optional<int> batch_size;
  std::optional<double> lr;
  std::int64_t max_steps = 0;
  double max_minutes = 0;
  std::string visible_to = "any";
  int min_points = 1;
  lde::nn::CpTrainOptions cp;
};

lde::cli::Register reg{
    "train-cp",
    "Train the collaborative-perception model (shared encoder, projection, attention fusion, decoder)",
    [](CLI::App& app) {
      auto a = std::make_shared<TrainCpArgs>();
      app.add_option("--data", a->data, "Multi-agent dataset: a directory or sim:PRESET[:SEED]")->required();
      app.add_option("--format", a->format, "Force a dataset reader; default: auto-detect");
      app.add_option("--profile", a->profile, "Detector profile: tiny, quick, paper, or a .yaml file")
          ->capture_default_str();
      app.add_option("--split", a->split, "Training split")->capture_default_str();
      app.add_option("--epochs", a->epochs, "Total epochs (a resumed run counts the earlier ones)")
          ->required()
          ->check(CLI::PositiveNumber);
      app.add_option("--init", a->init,
                     "Start from this checkpoint: single-agent (lde train; fresh fusion) or CP");
      app.add_option("--out", a->out, "CP checkpoint to write (atomically, during and after training)")
          ->required();
      app.add_option("--limit", a->limit, "Use only the first N frames of the split (0: all)")
          ->capture_default_str();
      app.add_option("--threads", a->threads, "LibTorch and pillarization threads (0: all hardware threads)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--device", a->device, "cpu, cuda, cuda:N")->capture_default_str();
      app.add_flag("--resume", a->resume, "Continue from the checkpoint at --out");
      app.add_flag("--no-augment", a->no_augment,
                   "Switch off the (all-agents-consistent) flip/rotation/scaling augmentation");
      app.add_option("--seed", a->seed, "Override the profile's train.seed");
      app.add_option("--batch-size", a->batch_size, "Override the profile's train.batch_size (frames)");
      app.add_option("--lr", a->lr, "Override the profile's train.lr");
      app.add_option("--max-steps", a->max_steps, "Stop (with a checkpoint) after this global step (0: none)")
          ->capture_default_str();
      app.add_option("--max-minutes", a->max_minutes,
                     "Stop (with a checkpoint) after this wall time; --resume continues (0: none)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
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
        lde::nn::DetectorConfig config = lde::nn::load_profile(a->profile);
        if (a->no_augment) config.train.augment.enabled = false;
        if (a->seed) config.train.seed = *a->seed;
        if (a->batch_size) config.train.batch_size = *a->batch_size;
        if (a->lr) config.train.lr = *a->lr;
        config.pillar.threads = a->threads;
        lde::nn::validate(config, "--profile " + a->profile + " with flags");
        a->cp.ground_truth.visible_to = lde::eval::visible_to_from_string(a->visible_to);
        a->cp.ground_truth.min_points = a->min_points;
        a->cp.limit = a->limit;
        lde::nn::validate(a->cp);
        const int threads = lde::nn::set_torch_threads(a->threads);
        const torch::Device device = lde::nn::parse_device(a->device);
        if (a->resume && !a->init.empty()) throw lde::UsageError("--resume and --init exclude each other");

        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        lde::nn::CooperativeModel model{nullptr};
        if (!a->resume) model = lde::nn::initial_cp_model(a->init, config, a->cp.fusion);
        lde::log().info("lde train-cp: {} split {}, profile {}, init {}, {} threads, device {}", a->data,
                        a->split, config.name, a->init.empty() ? "fresh" : a->init, threads, device.str());

        lde::nn::TrainRunOptions run;
        run.epochs = a->epochs;
        run.out = a->out;
        run.resume = a->resume;
        run.device = device;
        run.max_steps = a->max_steps;
        run.max_seconds = a->max_minutes * 60.0;
        run.stop = &g_stop;
        g_stop.store(false);
        auto previous = std::signal(SIGINT, on_sigint_cp);
        lde::nn::TrainResult result;
        try {
          result = lde::nn::train_cp(*dataset, a->split, config, a->cp, run, model);
        } catch (...) {
          std::signal(SIGINT, previous);
          throw;
        }
        std::signal(SIGINT, previous);
        lde::io::write_file_atomic(a->out + ".yaml", lde::nn::to_yaml(config));
        std::printf("%s after epoch %lld, step %lld (last loss %.4f, %.1f s); CP checkpoint %s\n",
                    result.interrupted ? "stopped" : "trained",
                    static_cast<long long>(result.state.epoch), static_cast<long long>(result.state.step),
                    result.state.last_loss, result.seconds, a->out.c_str());
        return result.interrupted && g_stop.load() ? 130 : 0;
      };
    }};

}  // namespace
