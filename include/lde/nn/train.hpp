#pragma once
// Training a PointPillars detector (docs/detector.md#training): Adam, augmentation, a loader that
// prepares the next batch while the step runs, seeded, progress with loss and ETA, NaN/Inf guard,
// atomic checkpoints with the training state, resume, clean stop on request (Ctrl-C).

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "lde/core/box.hpp"
#include "lde/core/dataset.hpp"
#include "lde/core/frame.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/pointpillars.hpp"

namespace lde::nn {

class Distributed;  // lde/nn/distributed.hpp

/// One training example in the learner's sensor frame.
struct TrainSample {
  core::PointCloud cloud;               // N×4 learner cloud
  std::vector<core::Box3D> boxes;       // targets (vehicle)
  std::vector<float> weights;           // loss weight per box of `boxes` (empty: all 1)
  std::vector<core::Box3D> ignored;     // boxes whose anchors get no class loss (self-training)
  std::string key;                      // "<sequence>/<index>", for messages
};

/// Where training samples come from (ground truth, pseudo labels, ...). `sample` must be safe to
/// call from the loader thread while the caller does nothing else with the source.
class SampleSource {
 public:
  virtual ~SampleSource() = default;
  virtual std::size_t size() const = 0;
  virtual TrainSample sample(std::size_t i) const = 0;
};

/// The learner's own cloud and its ground truth (lde::eval::learner_ground_truth) of a dataset
/// split; the first `limit` frames (0 = all). Samples are cached in memory after the first read.
class DatasetSamples : public SampleSource {
 public:
  DatasetSamples(const core::Dataset& dataset, const std::string& split, std::size_t limit = 0,
                 eval::GroundTruthOptions gt = {});
  std::size_t size() const override { return indices_.size(); }
  TrainSample sample(std::size_t i) const override;

 private:
  const core::Dataset& dataset_;
  std::vector<std::size_t> indices_;
  eval::GroundTruthOptions gt_;
  mutable std::mutex mutex_;
  mutable std::vector<std::shared_ptr<const TrainSample>> cache_;
};

/// Samples held in memory (tests, pseudo labels).
class VectorSamples : public SampleSource {
 public:
  explicit VectorSamples(std::vector<TrainSample> samples) : samples_(std::move(samples)) {}
  std::size_t size() const override { return samples_.size(); }
  TrainSample sample(std::size_t i) const override { return samples_.at(i); }

 private:
  std::vector<TrainSample> samples_;
};

/// Global flip (y → −y), rotation about z and scaling of the cloud and every box, drawn from `rng`.
void augment(TrainSample& sample, const AugmentOptions& options, std::mt19937_64& rng);

struct StepReport {
  std::int64_t epoch = 0;  // 0-based epoch of this step
  std::int64_t step = 0;   // 1-based global step just done
  double loss = 0, cls = 0, box = 0, dir = 0;
  std::int64_t num_positive = 0;
  double lr = 0;  // the optimizer's learning rate at this step
};

/// Where an epoch boundary is (TrainRunOptions::on_epoch_begin / on_epoch_end).
struct EpochEvent {
  std::int64_t epoch = 0;          // 0-based epoch starting or just finished
  std::int64_t step = 0;           // global steps done so far
  std::int64_t step_in_epoch = 0;  // at a begin: steps of this epoch already done (> 0 when a
                                   //   resumed run continues mid-epoch); at an end: its steps
  torch::nn::Module* model = nullptr;  // the model being trained (train mode; a hook that runs it
                                       //   in eval mode must switch it back)
};

struct TrainRunOptions {
  int epochs = 1;                     // total epochs of the run (a resumed run counts earlier ones)
  std::filesystem::path out;          // checkpoint written during and at the end of training
  bool resume = false;                // continue from `out` (its config must match)
  torch::Device device = torch::kCPU;
  core::BevRange range;               // detection range = grid of the training frames
  std::int64_t max_steps = 0;         // stop (with a checkpoint) after this global step; 0 = none
  double max_seconds = 0;             // stop (with a checkpoint) after this wall time; 0 = none
  std::optional<double> resume_lr;    // with `resume`: replaces the learning rate stored with the
                                      //   optimizer state (else the resumed run keeps its own)
  bool show_progress = true;          // lde::Progress bar/lines
  const std::atomic<bool>* stop = nullptr;     // set (e.g. by SIGINT): save and return
  std::function<void(const StepReport&)> on_step;  // called after every step
  /// Data-parallel training (lde/nn/distributed.hpp): this rank's shard of every epoch, gradients
  /// averaged over the ranks after backward, parameters from rank 0 at the start, checkpoints by
  /// rank 0 only. Null: one process.
  Distributed* distributed = nullptr;
  /// With `distributed`: BatchNorm normalises by all ranks' batches together (SyncBN,
  /// lde/nn/batchnorm.hpp), so N ranks × batch b compute what one process with batch N·b computes.
  /// False: by each rank's own batch (DDP's default; poor with one or two frames per rank).
  bool sync_batchnorm = true;
  /// At the run's planned end (its epochs or max_steps; not after the time box or a stop request,
  /// which --resume continues): BatchNorm's statistics recomputed exactly over the
  /// first N training samples, unaugmented, in batches of the training size ("precise BN",
  /// recompute_batchnorm), and the checkpoint written again. A time-boxed run at a constant rate
  /// otherwise ends with running averages that lag the weights (docs/results.md, issue 16). 0: off.
  std::size_t precise_bn_samples = 0;
  /// Called before each epoch's sample order is drawn (also for the epoch a resumed run continues),
  /// on the training thread with no batch being prepared: the place to change what `samples`
  /// yields (a curriculum's label selection, regenerated pseudo labels).
  std::function<void(const EpochEvent&)> on_epoch_begin;
  /// Called after an epoch's last step, before its checkpoint is written (per-epoch evaluation).
  std::function<void(const EpochEvent&)> on_epoch_end;
};

/// Why a training run returned.
enum class StopReason {
  completed,       // every epoch done
  max_steps,       // TrainRunOptions::max_steps reached (--max-steps)
  time_box,        // TrainRunOptions::max_seconds elapsed (--max-minutes)
  stop_requested,  // TrainRunOptions::stop set (Ctrl-C)
};

struct TrainResult {
  TrainState state;
  std::vector<double> losses;  // loss of every step of this run
  bool interrupted = false;    // stopped before the last epoch (by `stop`, max_steps, max_seconds)
  StopReason stop = StopReason::completed;  // why it returned (`completed` iff !interrupted)
  double seconds = 0;
};

/// What a run starting after `step` global steps will do, for its start line: the steps it goes
/// to, the limit that binds among the epochs and max_steps, and the time box (max_seconds) with
/// the rate below which it binds. E.g. "steps 1..400 (200 epochs of 2); time box 3m00s
/// (--max-minutes), which binds below 2.22 steps/s".
std::string describe_run_limits(std::int64_t step, std::int64_t steps_per_epoch,
                                const TrainRunOptions& options);

/// Where and why a run stopped, for its closing line: "stopped on its 3m00s time box
/// (--max-minutes) at step 410, in epoch 205/1000", "trained to step 4, after epoch 2/2".
std::string describe_stop(const TrainResult& result, const TrainRunOptions& options);

/// Trains `model` (a fresh one from `config` when null) on `samples`. Throws Error on a NaN/Inf
/// loss after keeping the last good checkpoint at `out`; DataError when --resume finds a
/// checkpoint of another architecture.
TrainResult train_detector(const SampleSource& samples, const DetectorConfig& config,
                           const TrainRunOptions& options, PointPillars model = nullptr);

}  // namespace lde::nn
