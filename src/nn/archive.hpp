#pragma once
// What PointPillars and CP checkpoints share (internal to lde_nn): one LibTorch archive with a kind,
// a format version and the detector config, the module's tensors under "model", and — for training
// checkpoints — the Adam state and the TrainState; written atomically. Every read failure is a
// DataError naming the checkpoint and the archive key.

#include <filesystem>
#include <optional>
#include <string>

#include <torch/torch.h>

#include "lde/nn/checkpoint.hpp"
#include "lde/nn/config.hpp"

namespace lde::nn::archive {

inline constexpr const char* kKindKey = "lde_kind";
inline constexpr const char* kFormatKey = "lde_format_version";
inline constexpr const char* kConfigKey = "lde_config";
inline constexpr const char* kModelKey = "model";
inline constexpr const char* kOptimizerKey = "optimizer";
inline constexpr const char* kStateKey = "train_state";

/// The kind, format version and config of a new archive.
torch::serialize::OutputArchive begin(const char* kind, std::int64_t format_version,
                                      const DetectorConfig& config);

/// Adds the module's parameters and buffers (CPU copies, so a CUDA run's checkpoint loads
/// anywhere) and, when given, the optimizer state and training state; writes `ar` atomically.
void finish_and_save(const std::filesystem::path& path, torch::serialize::OutputArchive& ar,
                     torch::nn::Module& model, torch::optim::Adam* optimizer,
                     const TrainState* state);

/// Opens `path`; IoError when unreadable, DataError when not a LibTorch archive.
torch::serialize::InputArchive open(const std::filesystem::path& path);

/// The archive's kind ("" when it has none).
std::string kind_of(torch::serialize::InputArchive& ar);

/// Checks kind and format version and returns the stored config (DataError on any mismatch;
/// `what` names the expected kind in the message, e.g. "PointPillars checkpoint").
DetectorConfig read_header(torch::serialize::InputArchive& ar, const std::filesystem::path& path,
                           const char* kind, std::int64_t format_version, const char* what);

/// DataError unless `stored` has the architecture of `expected` (when given).
void check_architecture(const DetectorConfig& stored, const DetectorConfig* expected,
                        const std::filesystem::path& path);

/// A value under `key` of `ar` (DataError "section.key missing" when absent).
c10::IValue read_value(torch::serialize::InputArchive& ar, const std::string& key,
                       const std::filesystem::path& path, const std::string& section = "");

/// Copies the stored tensors into `model` (which must have the stored architecture) and puts it
/// in eval mode.
void load_module(torch::serialize::InputArchive& ar, torch::nn::Module& model,
                 const std::filesystem::path& path);

/// The training state, when the archive has one.
std::optional<TrainState> read_train_state(torch::serialize::InputArchive& ar,
                                           const std::filesystem::path& path);

/// Restores the Adam state stored in `path` into `optimizer`.
void load_optimizer(const std::filesystem::path& path, torch::optim::Adam& optimizer);

}  // namespace lde::nn::archive
