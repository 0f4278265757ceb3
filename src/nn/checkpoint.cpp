#include "lde/nn/checkpoint.hpp"

#include "archive.hpp"
#include "lde/core/error.hpp"

namespace lde::nn {

namespace {

constexpr const char* kKind = "lde-pointpillars";
constexpr const char* kWhat = "PointPillars checkpoint";

}  // namespace

void save_checkpoint(const std::filesystem::path& path, PointPillars& model,
                     torch::optim::Adam* optimizer, const TrainState* state) {
  auto ar = archive::begin(kKind, kCheckpointFormatVersion, model->config());
  archive::finish_and_save(path, ar, *model, optimizer, state);
}

DetectorConfig checkpoint_config(const std::filesystem::path& path) {
  auto ar = archive::open(path);
  return archive::read_header(ar, path, kKind, kCheckpointFormatVersion, kWhat);
}

LoadedCheckpoint load_checkpoint(const std::filesystem::path& path, const DetectorConfig* expected) {
  auto ar = archive::open(path);
  LoadedCheckpoint out;
  out.config = archive::read_header(ar, path, kKind, kCheckpointFormatVersion, kWhat);
  out.format_version = kCheckpointFormatVersion;
  archive::check_architecture(out.config, expected, path);
  out.model = PointPillars(out.config);
  archive::load_module(ar, *out.model, path);
  out.state = archive::read_train_state(ar, path);
  return out;
}

void load_optimizer_state(const std::filesystem::path& path, torch::optim::Adam& optimizer) {
  archive::load_optimizer(path, optimizer);
}

}  // namespace lde::nn
