#include "lde/nn/checkpoint.hpp"

#include <fstream>
#include <sstream>

#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::nn {

namespace {

constexpr const char* kFormatKey = "lde_format_version";
constexpr const char* kKindKey = "lde_kind";
constexpr const char* kKind = "lde-pointpillars";
constexpr const char* kConfigKey = "lde_config";
constexpr const char* kModelKey = "model";
constexpr const char* kOptimizerKey = "optimizer";
constexpr const char* kStateKey = "train_state";

std::string read_all(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path.string(), "cannot open the checkpoint");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Opens the archive or throws DataError: a LibTorch archive is a zip file with a pickled module.
torch::serialize::InputArchive open_archive(const std::filesystem::path& path) {
  const std::string bytes = read_all(path);
  if (bytes.empty()) throw DataError(path.string(), "", "empty checkpoint file");
  torch::serialize::InputArchive ar;
  try {
    ar.load_from(bytes.data(), bytes.size(), torch::kCPU);
  } catch (const c10::Error& e) {
    throw DataError(path.string(), "", "not a readable LDE checkpoint (corrupt or truncated)");
  } catch (const std::exception& e) {
    throw DataError(path.string(), "", std::string("not a readable LDE checkpoint: ") + e.what());
  }
  return ar;
}

c10::IValue read_value(torch::serialize::InputArchive& ar, const std::string& key,
                       const std::filesystem::path& path) {
  c10::IValue v;
  if (!ar.try_read(key, v)) throw DataError(path.string(), key, "missing from the checkpoint");
  return v;
}

std::string read_string(torch::serialize::InputArchive& ar, const std::string& key,
                        const std::filesystem::path& path) {
  auto v = read_value(ar, key, path);
  if (!v.isString()) throw DataError(path.string(), key, "must be a string");
  return v.toStringRef();
}

std::int64_t read_int(torch::serialize::InputArchive& ar, const std::string& key,
                      const std::filesystem::path& path) {
  auto v = read_value(ar, key, path);
  if (!v.isInt()) throw DataError(path.string(), key, "must be an integer");
  return v.toInt();
}

DetectorConfig header(torch::serialize::InputArchive& ar, const std::filesystem::path& path,
                      std::int64_t* version) {
  c10::IValue kind;
  if (!ar.try_read(kKindKey, kind) || !kind.isString() || kind.toStringRef() != kKind) {
    throw DataError(path.string(), kKindKey, "not an LDE PointPillars checkpoint");
  }
  const std::int64_t v = read_int(ar, kFormatKey, path);
  if (v != kCheckpointFormatVersion) {
    throw DataError(path.string(), kFormatKey,
                    "checkpoint format version " + std::to_string(v) + ", this build reads " +
                        std::to_string(kCheckpointFormatVersion));
  }
  if (version) *version = v;
  const std::string yaml = read_string(ar, kConfigKey, path);
  try {
    return config_from_yaml(yaml, path.string() + ":" + kConfigKey);
  } catch (const ConfigError& e) {
    throw DataError(path.string(), kConfigKey, std::string("stored config is invalid: ") + e.what());
  }
}

}  // namespace

void save_checkpoint(const std::filesystem::path& path, PointPillars& model,
                     torch::optim::Adam* optimizer, const TrainState* state) {
  torch::serialize::OutputArchive ar;
  ar.write(kKindKey, c10::IValue(std::string(kKind)));
  ar.write(kFormatKey, c10::IValue(kCheckpointFormatVersion));
  ar.write(kConfigKey, c10::IValue(to_yaml(model->config())));
  {
    // Saved from CPU copies so a checkpoint of a CUDA run loads anywhere.
    torch::serialize::OutputArchive m;
    torch::NoGradGuard no_grad;
    for (const auto& p : model->named_parameters()) m.write(p.key(), p.value().detach().cpu());
    for (const auto& b : model->named_buffers()) m.write(b.key(), b.value().detach().cpu(), true);
    ar.write(kModelKey, m);
  }
  if (optimizer) {
    torch::serialize::OutputArchive o;
    optimizer->save(o);
    ar.write(kOptimizerKey, o);
  }
  if (state) {
    torch::serialize::OutputArchive s;
    s.write("epoch", c10::IValue(state->epoch));
    s.write("step", c10::IValue(state->step));
    s.write("step_in_epoch", c10::IValue(state->step_in_epoch));
    s.write("rng_state", c10::IValue(state->rng_state));
    s.write("last_loss", c10::IValue(state->last_loss));
    ar.write(kStateKey, s);
  }
  std::ostringstream os;
  ar.save_to(os);
  const std::string bytes = os.str();
  if (!path.parent_path().empty()) {
    std::error_code ec;
    std::filesystem::create_directories(path.parent_path(), ec);
  }
  io::write_file_atomic(path, std::string_view(bytes));
}

DetectorConfig checkpoint_config(const std::filesystem::path& path) {
  auto ar = open_archive(path);
  return header(ar, path, nullptr);
}

LoadedCheckpoint load_checkpoint(const std::filesystem::path& path, const DetectorConfig* expected) {
  auto ar = open_archive(path);
  LoadedCheckpoint out;
  out.config = header(ar, path, &out.format_version);
  if (expected && !expected->same_architecture(out.config)) {
    throw DataError(path.string(), kConfigKey,
                    "checkpoint holds a model of profile '" + out.config.name +
                        "' whose architecture differs from the requested profile '" +
                        expected->name + "'");
  }
  out.model = PointPillars(out.config);
  torch::serialize::InputArchive m;
  if (!ar.try_read(kModelKey, m)) throw DataError(path.string(), kModelKey, "missing model weights");
  torch::NoGradGuard no_grad;
  auto load_into = [&](const std::string& name, torch::Tensor& target, bool is_buffer) {
    torch::Tensor t;
    if (!m.try_read(name, t, is_buffer)) {
      throw DataError(path.string(), std::string(kModelKey) + "." + name, "missing tensor");
    }
    if (t.sizes() != target.sizes() || t.scalar_type() != target.scalar_type()) {
      throw DataError(path.string(), std::string(kModelKey) + "." + name,
                      "tensor shape/type does not match the stored config");
    }
    target.copy_(t);
  };
  for (auto& p : out.model->named_parameters()) load_into(p.key(), p.value(), false);
  for (auto& b : out.model->named_buffers()) load_into(b.key(), b.value(), true);
  out.model->eval();

  torch::serialize::InputArchive s;
  if (ar.try_read(kStateKey, s)) {
    TrainState st;
    auto get = [&](const char* key) {
      c10::IValue v;
      if (!s.try_read(key, v)) throw DataError(path.string(), std::string(kStateKey) + "." + key, "missing");
      return v;
    };
    try {
      st.epoch = get("epoch").toInt();
      st.step = get("step").toInt();
      st.step_in_epoch = get("step_in_epoch").toInt();
      st.rng_state = get("rng_state").toStringRef();
      st.last_loss = get("last_loss").toDouble();
    } catch (const c10::Error&) {
      throw DataError(path.string(), kStateKey, "training state of the wrong type");
    }
    out.state = st;
  }
  return out;
}

void load_optimizer_state(const std::filesystem::path& path, torch::optim::Adam& optimizer) {
  auto ar = open_archive(path);
  torch::serialize::InputArchive o;
  if (!ar.try_read(kOptimizerKey, o)) {
    throw DataError(path.string(), kOptimizerKey, "checkpoint has no optimizer state (not a training checkpoint)");
  }
  try {
    optimizer.load(o);
  } catch (const c10::Error& e) {
    throw DataError(path.string(), kOptimizerKey, "optimizer state does not fit this model");
  }
}

}  // namespace lde::nn
