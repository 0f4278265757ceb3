#pragma once
// Adapting the learner's single-agent detector on the target domain (paper §IV-D, docs/methods.md):
// one fine-tuning loop for every method (nn::train_detector with per-epoch hooks), the method
// deciding only what it trains on each epoch.
//
// Files of a run with output OUT.pt:
//   OUT.pt          the adapted detector (a training checkpoint: --resume continues it)
//   OUT.json        the run's record: options, provenance of the labels, and per epoch the loss,
//                   the labels used and AP on the target val split (written after every epoch)
//   OUT.st.json     (st only) the self-training labels in use, so a resumed run has them

#include <torch/torch.h>

#include <array>
#include <atomic>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "lde/adapt/labels.hpp"
#include "lde/adapt/method.hpp"
#include "lde/core/dataset.hpp"

namespace lde::adapt {

/// τ_c for `epochs` epochs (paper §V-A: 0.75 for epochs 1–3, 0.5 for 4–7, 0.25 for 8–10).
struct CurriculumStage {
  int epochs = 1;
  double tau = 0.25;
};

/// The paper's schedule.
std::vector<CurriculumStage> paper_curriculum();
/// τ_c of 0-based `epoch` (the last stage's τ beyond the schedule).
double curriculum_tau(const std::vector<CurriculumStage>& schedule, std::int64_t epoch);

/// One frame's training targets under τ_c: every label not flagged `ignore` with score ≥ tau is a
/// target (with its weight); flagged labels, and with `ignore_below` those under tau, are ignored
/// by the target assigner; with !ignore_below the labels under tau are dropped (background).
struct SelectedLabels {
  std::vector<core::Box3D> boxes;
  std::vector<float> weights;  // one per box; empty when every weight is 1
  std::vector<core::Box3D> ignored;
};
SelectedLabels select_labels(std::span<const Label> labels, double tau, bool ignore_below);

struct AdaptOptions {
  int epochs = 10;   // paper §V-A (every method the same)
  double lr = 1e-5;  // Adam, paper §V-A
  /// LDE's curriculum (lde, lde-full). Off (--no-curriculum, Table III): τ = the label threshold
  /// (0.25) for every epoch.
  bool curriculum = true;
  std::vector<CurriculumStage> schedule = paper_curriculum();
  /// Labels below the epoch's τ_c: ignored by the target assigner (true, ours) or dropped, i.e.
  /// their anchors become negatives (false). The paper says only that training starts from "a
  /// high-quality subset"; turning the not-yet-admitted boxes into background would teach the
  /// detector to suppress exactly the objects the later epochs admit.
  bool ignore_below_tau = true;
  int st_regenerate_every =
      2;  // st: labels regenerated from the current model (ST3D, docs/methods.md#st)
  LabelOptions st_labels;         // st: the thresholds of the regenerated labels
  bool augment = true;            // the profile's flip/rotation/scaling during fine-tuning
  std::string val_split = "val";  // per-epoch AP (curves, never model selection)
  std::size_t val_limit = 0;      // first N val frames (0: all)
  bool eval_each_epoch = true;
  std::size_t limit = 0;              // first N adaptation frames (0: all)
  std::optional<std::uint64_t> seed;  // replaces the profile's train.seed
  std::optional<int> batch_size;      // replaces the profile's batch size
  std::int64_t max_steps = 0;         // stop with a checkpoint (0: none)
  double max_seconds = 0;             // stop with a checkpoint (0: none)
  bool resume = false;
  torch::Device device = torch::kCPU;
  bool show_progress = true;
  const std::atomic<bool>* stop = nullptr;  // set by SIGINT: save and return
  // sn: statistical normalisation (Wang et al. 2020)
  std::string source_split = "train";
  std::size_t source_limit = 0;
  std::optional<std::array<double, 3>> target_mean_lwh_m;  // target mean size (domain metadata)
};

/// Throws ConfigError naming the option.
void validate(const AdaptOptions& options);

struct AdaptInputs {
  const core::Dataset* target = nullptr;  // the target domain (adaptation and val splits)
  std::string target_name;
  const core::Dataset* source = nullptr;  // sn only: the source domain
  std::string source_name;
  std::filesystem::path model;  // the source-trained PointPillars checkpoint
  std::filesystem::path out;    // OUT.pt
  /// The method's labels on the adaptation split (make_labels or a --labels file); st makes its
  /// own from `model` when absent, cpd/dota from the data.
  const LabelSet* labels = nullptr;
};

struct EpochRecord {
  int epoch = 0;   // 1-based
  double tau = 0;  // τ_c in force (0 where it does not apply)
  double mean_loss = 0;
  std::int64_t steps = 0;
  std::size_t labels_used = 0, labels_ignored = 0;
  nlohmann::ordered_json val;  // {"ap30", "ap50", "ap70", …} on the val split (null: not evaluated)
  double seconds = 0;
};

struct AdaptResult {
  std::vector<EpochRecord> history;
  bool interrupted = false;  // stopped by the time box, max steps or a signal (--resume continues)
  std::int64_t steps = 0;
  std::int64_t epochs_done = 0;
  double seconds = 0;
  nlohmann::ordered_json record;  // what OUT.json holds
};

/// Runs `method` and writes OUT.pt and OUT.json. pretrained writes the source model unchanged;
/// adabn the model with its BN statistics recomputed over the adaptation split; every other
/// method fine-tunes for `epochs` epochs. Resumable (`resume`), time-boxed (`max_seconds`).
AdaptResult adapt_detector(const AdaptMethod& method, const AdaptInputs& inputs,
                           const AdaptOptions& options);

/// AP@0.3/0.5/0.7 of a PointPillars (in eval mode) on frames `indices` of `dataset`, against the
/// learner's ground truth: {"ap30": …, "ap50": …, "ap70": …, "frames": n, "gt": n}.
nlohmann::ordered_json evaluate_detector(nn::Detector& detector, const core::Dataset& dataset,
                                         const std::vector<std::size_t>& indices,
                                         bool show_progress = false);

}  // namespace lde::adapt
