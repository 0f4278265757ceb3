// lde adapt: adapt the learner's source-trained detector to the target domain with one method of
// the paper's Table I (docs/methods.md). Labels come from --labels (lde labels) or are made here,
// through the label cache. Writes OUT.pt (resumable), OUT.json (per-epoch loss, labels, val AP).
// Ctrl-C saves and exits (130); --max-minutes stops with a checkpoint that --resume continues.
#include <atomic>
#include <cstdio>
#include <filesystem>

#include "../command.hpp"
#include "../interrupt.hpp"
#include "adapt_options.hpp"
#include "lde/adapt/adapt.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/nn/distributed.hpp"
#include "lde/nn/tensor.hpp"
#include "train_options.hpp"

namespace {

struct AdaptArgs {
  lde::cli::adapt_args::LabelArgs labels;
  std::string labels_file;
  std::string out;
  lde::adapt::AdaptOptions options;
  bool no_curriculum = false;
  bool drop_below_tau = false;
  bool no_augment = false;
  std::optional<unsigned long long> seed;
  double max_minutes = 0;
  std::string source_data;
  std::vector<double> target_size;
};

int run(AdaptArgs& a) {
  using namespace lde;
  // One process only, for now (docs/distributed.md): under lde launch every rank would make the
  // labels, evaluate and write OUT.pt/OUT.json on its own, each a whole run.
  if (const auto dist = nn::distributed_from_env(); dist && dist->world_size > 1) {
    throw UsageError("lde adapt does not train data-parallel yet (WORLD_SIZE=" +
                     std::to_string(dist->world_size) +
                     "); run it as one process, without lde launch");
  }
  const auto& method = adapt::method_from_string(a.labels.method);
  const adapt::MethodTraits& traits = method.traits();
  auto& o = a.options;
  o.curriculum = !a.no_curriculum;
  o.ignore_below_tau = !a.drop_below_tau;
  o.augment = !a.no_augment;
  if (a.seed) o.seed = *a.seed;
  o.max_seconds = a.max_minutes * 60.0;
  o.limit = a.labels.limit;
  if (!a.target_size.empty()) {
    if (a.target_size.size() != 3) throw UsageError("--target-size takes L,W,H in m");
    o.target_mean_lwh_m =
        std::array<double, 3>{a.target_size[0], a.target_size[1], a.target_size[2]};
  }
  if (traits.source_data && a.source_data.empty()) {
    throw UsageError("--method " + a.labels.method +
                     " needs --source-data (the source domain it normalises)");
  }
  if (!traits.source_data && (!a.source_data.empty() || !a.target_size.empty())) {
    throw UsageError("--source-data/--target-size apply to --method sn only");
  }
  if (a.no_curriculum && !traits.curriculum) {
    throw UsageError("--no-curriculum applies to the curriculum methods (lde, lde-full) only");
  }
  if (!a.labels_file.empty() && !traits.target_labels) {
    throw UsageError("--labels: --method " + a.labels.method + " does not train on a label file");
  }
  adapt::LabelOptions label_options;
  if (a.labels_file.empty()) label_options = cli::adapt_args::label_options(a.labels, method);
  o.st_labels = a.labels.options;
  adapt::validate(o);

  const int threads = nn::set_torch_threads(a.labels.threads);
  o.device = nn::parse_device(a.labels.device);
  data::OpenOptions open;
  open.format = a.labels.format;
  const auto target = data::open_dataset(a.labels.data, open);

  // The labels: a file made by lde labels (checked against the data), or made here (cached); st
  // resumed too: its first labels are the source model's (cached).
  adapt::LabelInputs label_inputs;
  label_inputs.dataset = target.get();
  label_inputs.data_name = a.labels.data;
  label_inputs.split = "train";
  label_inputs.limit = a.labels.limit;
  label_inputs.model = a.labels.model;
  label_inputs.cp_model = a.labels.cp_model;
  label_inputs.device = o.device;
  const std::filesystem::path cache_dir =
      a.labels.cache.empty() ? std::filesystem::absolute(a.out).parent_path() / ".lde-cache"
                             : std::filesystem::path(a.labels.cache);
  const adapt::LabelCache cache(cache_dir);
  const std::optional<adapt::LabelSet> labels = adapt::resolve_labels(
      method, label_inputs, label_options, {a.labels_file, a.labels.no_cache ? nullptr : &cache});

  std::unique_ptr<core::Dataset> source;
  adapt::AdaptInputs in;
  in.target = target.get();
  in.target_name = a.labels.data;
  in.model = a.labels.model;
  in.out = a.out;
  in.labels = labels ? &*labels : nullptr;
  if (!a.source_data.empty()) {
    source = data::open_dataset(a.source_data, {});
    in.source = source.get();
    in.source_name = a.source_data;
  }
  log().info("lde adapt: method {}, {} threads, device {}, output {}", a.labels.method, threads,
             o.device.str(), a.out);

  adapt::AdaptResult r;
  {
    const cli::StopOnSigint sigint;
    o.stop = sigint.flag();
    r = adapt::adapt_detector(method, in, o);
  }

  if (!r.history.empty() && !r.history.back().val.is_null()) {
    const auto& v = r.history.back().val;
    std::printf("val AP@0.3/0.5/0.7 after epoch %d: %.1f / %.1f / %.1f\n", r.history.back().epoch,
                100 * v.value("ap30", 0.0), 100 * v.value("ap50", 0.0), 100 * v.value("ap70", 0.0));
  }
  if (r.interrupted) {
    std::printf(
        "stopped after epoch %lld, step %lld (%.1f s): continue with --resume; checkpoint %s\n",
        static_cast<long long>(r.epochs_done), static_cast<long long>(r.steps), r.seconds,
        a.out.c_str());
    return cli::StopOnSigint::requested() ? 130 : 0;
  }
  std::printf("adapted (%s, %lld steps, %.1f s); checkpoint %s, record %s\n",
              a.labels.method.c_str(), static_cast<long long>(r.steps), r.seconds, a.out.c_str(),
              std::filesystem::path(a.out).replace_extension(".json").c_str());
  return 0;
}

lde::cli::Register reg{
    "adapt", "Adapt the learner's detector to the target domain with one method (paper Table I)",
    [](CLI::App& app) {
      auto a = std::make_shared<AdaptArgs>();
      lde::cli::adapt_args::add_label_options(app, a->labels);
      auto& o = a->options;
      app.add_option("--labels", a->labels_file,
                     "Label file made by lde labels (else made here, cached)");
      app.add_option("--out", a->out,
                     "Adapted checkpoint (OUT.pt; OUT.json holds the per-epoch record)")
          ->required();
      app.add_option("--epochs", o.epochs, "Epochs (paper: 10)")
          ->capture_default_str()
          ->check(CLI::PositiveNumber);
      app.add_option("--lr", o.lr, "Adam learning rate (paper: 1e-5)")
          ->capture_default_str()
          ->check(CLI::PositiveNumber);
      app.add_option("--batch-size", o.batch_size, "Frames per step (default: the profile's)");
      app.add_option("--seed", a->seed, "Replaces the profile's train.seed");
      app.add_flag("--no-curriculum", a->no_curriculum,
                   "Ablation: tau = 0.25 for every epoch (lde, lde-full)");
      app.add_flag("--drop-below-tau", a->drop_below_tau,
                   "Curriculum: labels below tau_c become background instead of being ignored");
      app.add_flag("--no-augment", a->no_augment, "No flip/rotation/scaling during fine-tuning");
      app.add_option("--val-limit", o.val_limit,
                     "Only the first N val frames for the per-epoch AP (0: all)")
          ->capture_default_str();
      app.add_flag("!--no-val", o.eval_each_epoch, "No per-epoch AP on the val split");
      app.add_option("--source-data", a->source_data,
                     "sn: the source dataset (its train split is normalised)");
      app.add_option("--source-limit", o.source_limit,
                     "sn: only the first N source frames (0: all)")
          ->capture_default_str();
      app.add_option("--target-size", a->target_size,
                     "sn: the target's mean vehicle L,W,H in m (default: the simulator preset's "
                     "statistics)")
          ->delimiter(',');
      app.add_flag("--resume", o.resume, "Continue the run at --out");
      app.add_option("--max-steps", o.max_steps,
                     "Stop (with a checkpoint) after this global step (0: none)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--max-minutes", a->max_minutes,
                     "Stop (with a checkpoint) after this wall time (0: none)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      return [a] { return run(*a); };
    }};

}  // namespace
