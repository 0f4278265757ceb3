#pragma once
// Checkpoints (docs/formats.md#checkpoints-lde-train-lde-train-cp): the model's parameters and
// buffers, the config that built it, a format version and — for training checkpoints — the training
// state (Adam state, epoch, step, RNG). One LibTorch archive, written atomically (temporary file +
// rename).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include <torch/torch.h>

#include "lde/nn/config.hpp"
#include "lde/nn/pointpillars.hpp"

namespace lde::nn {

inline constexpr std::int64_t kCheckpointFormatVersion = 1;

/// Where a training run stands (restored by --resume).
struct TrainState {
  std::int64_t epoch = 0;        // epochs completed
  std::int64_t step = 0;         // optimiser steps completed
  std::int64_t step_in_epoch = 0;  // steps of the current (incomplete) epoch already done
  std::string rng_state;         // the trainer's std::mt19937_64 state (text)
  double last_loss = 0;          // loss of the last step
  double lr = 0;                 // learning rate of the run (0: not recorded — older checkpoints)
  std::int64_t world_size = 1;   // data-parallel ranks that wrote it (step_in_epoch counts their
                                 //   shard's steps; absent in older checkpoints: 1)
};

/// Saves model (+ optimizer and state when given) atomically to `path`; throws IoError.
void save_checkpoint(const std::filesystem::path& path, PointPillars& model,
                     torch::optim::Adam* optimizer = nullptr, const TrainState* state = nullptr);

struct LoadedCheckpoint {
  DetectorConfig config;
  PointPillars model{nullptr};       // on CPU, eval mode
  std::optional<TrainState> state;   // present in training checkpoints
  std::int64_t format_version = 0;
};

/// Loads a checkpoint. Throws IoError when unreadable, DataError (path, field) when corrupt, of
/// another format version or inconsistent; when `expected` is given and its architecture differs
/// from the checkpoint's, throws DataError naming the differing config.
LoadedCheckpoint load_checkpoint(const std::filesystem::path& path,
                                 const DetectorConfig* expected = nullptr);

/// Restores the Adam state saved in `path` (a PointPillars or CP training checkpoint) into
/// `optimizer` (built over the model's parameters). Throws DataError when the checkpoint has none.
void load_optimizer_state(const std::filesystem::path& path, torch::optim::Adam& optimizer);

/// Reads only the config stored in a checkpoint.
DetectorConfig checkpoint_config(const std::filesystem::path& path);

}  // namespace lde::nn
