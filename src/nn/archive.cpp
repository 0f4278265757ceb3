#include "archive.hpp"

#include <sstream>

#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/pt_archive.hpp"

namespace lde::nn::archive {

torch::serialize::OutputArchive begin(const char* kind, std::int64_t format_version,
                                      const DetectorConfig& config) {
  torch::serialize::OutputArchive ar;
  ar.write(kKindKey, c10::IValue(std::string(kind)));
  ar.write(kFormatKey, c10::IValue(format_version));
  ar.write(kConfigKey, c10::IValue(to_yaml(config)));
  return ar;
}

void finish_and_save(const std::filesystem::path& path, torch::serialize::OutputArchive& ar,
                     torch::nn::Module& model, torch::optim::Adam* optimizer,
                     const TrainState* state) {
  {
    torch::serialize::OutputArchive m;
    torch::NoGradGuard no_grad;
    for (const auto& p : model.named_parameters()) m.write(p.key(), p.value().detach().cpu());
    for (const auto& b : model.named_buffers()) m.write(b.key(), b.value().detach().cpu(), true);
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
    s.write("lr", c10::IValue(state->lr));
    s.write("world_size", c10::IValue(state->world_size));
    ar.write(kStateKey, s);
  }
  std::ostringstream os;
  ar.save_to(os);
  if (!path.parent_path().empty()) {
    std::error_code ec;
    std::filesystem::create_directories(path.parent_path(), ec);
  }
  io::write_file_atomic(path, std::string_view(os.str()));
}

torch::serialize::InputArchive open(const std::filesystem::path& path) {
  const std::string bytes = io::read_file(path);
  if (bytes.empty()) throw DataError(path.string(), "", "empty checkpoint file");
  // What LibTorch's loader trusts (storage sizes, memo indices) is checked before it sees the file.
  io::check_pt_archive(bytes, path.string());
  torch::serialize::InputArchive ar;
  try {
    ar.load_from(bytes.data(), bytes.size(), torch::kCPU);
  } catch (const c10::Error&) {
    throw DataError(path.string(), "", "not a readable LDE checkpoint (corrupt or truncated)");
  } catch (const std::exception& e) {
    throw DataError(path.string(), "", std::string("not a readable LDE checkpoint: ") + e.what());
  }
  return ar;
}

std::string kind_of(torch::serialize::InputArchive& ar) {
  c10::IValue kind;
  if (!ar.try_read(kKindKey, kind) || !kind.isString()) return "";
  return kind.toStringRef();
}

c10::IValue read_value(torch::serialize::InputArchive& ar, const std::string& key,
                       const std::filesystem::path& path, const std::string& section) {
  c10::IValue v;
  if (!ar.try_read(key, v)) {
    throw DataError(path.string(), section.empty() ? key : section + "." + key,
                    "missing from the checkpoint");
  }
  return v;
}

DetectorConfig read_header(torch::serialize::InputArchive& ar, const std::filesystem::path& path,
                           const char* kind, std::int64_t format_version, const char* what) {
  const std::string k = kind_of(ar);
  if (k != kind) {
    throw DataError(path.string(), kKindKey,
                    k.empty() ? std::string("not an LDE checkpoint")
                              : "a '" + k + "' checkpoint, not a " + what);
  }
  const c10::IValue v = read_value(ar, kFormatKey, path);
  if (!v.isInt()) throw DataError(path.string(), kFormatKey, "must be an integer");
  if (v.toInt() != format_version) {
    throw DataError(path.string(), kFormatKey,
                    std::string(what) + " format version " + std::to_string(v.toInt()) +
                        ", this build reads " + std::to_string(format_version));
  }
  const c10::IValue yaml = read_value(ar, kConfigKey, path);
  if (!yaml.isString()) throw DataError(path.string(), kConfigKey, "must be a string");
  try {
    return config_from_yaml(yaml.toStringRef(), path.string() + ":" + kConfigKey);
  } catch (const ConfigError& e) {
    throw DataError(path.string(), kConfigKey, std::string("stored config is invalid: ") + e.what());
  }
}

void check_architecture(const DetectorConfig& stored, const DetectorConfig* expected,
                        const std::filesystem::path& path) {
  if (expected && !expected->same_architecture(stored)) {
    throw DataError(path.string(), kConfigKey,
                    "checkpoint holds a model of profile '" + stored.name +
                        "' whose architecture differs from the requested profile '" +
                        expected->name + "'");
  }
}

void load_module(torch::serialize::InputArchive& ar, torch::nn::Module& model,
                 const std::filesystem::path& path) {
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
  for (auto& p : model.named_parameters()) load_into(p.key(), p.value(), false);
  for (auto& b : model.named_buffers()) load_into(b.key(), b.value(), true);
  model.eval();
}

std::optional<TrainState> read_train_state(torch::serialize::InputArchive& ar,
                                           const std::filesystem::path& path) {
  torch::serialize::InputArchive s;
  if (!ar.try_read(kStateKey, s)) return std::nullopt;
  TrainState st;
  try {
    st.epoch = read_value(s, "epoch", path, kStateKey).toInt();
    st.step = read_value(s, "step", path, kStateKey).toInt();
    st.step_in_epoch = read_value(s, "step_in_epoch", path, kStateKey).toInt();
    st.rng_state = read_value(s, "rng_state", path, kStateKey).toStringRef();
    st.last_loss = read_value(s, "last_loss", path, kStateKey).toDouble();
    c10::IValue lr;  // absent in checkpoints written before the rate was recorded
    if (s.try_read("lr", lr)) st.lr = lr.toDouble();
    c10::IValue world;  // absent before data-parallel training
    if (s.try_read("world_size", world)) st.world_size = world.toInt();
  } catch (const c10::Error&) {
    throw DataError(path.string(), kStateKey, "training state of the wrong type");
  }
  return st;
}

void load_optimizer(const std::filesystem::path& path, torch::optim::Adam& optimizer) {
  auto ar = open(path);
  torch::serialize::InputArchive o;
  if (!ar.try_read(kOptimizerKey, o)) {
    throw DataError(path.string(), kOptimizerKey,
                    "checkpoint has no optimizer state (not a training checkpoint)");
  }
  try {
    optimizer.load(o);
  } catch (const c10::Error&) {
    throw DataError(path.string(), kOptimizerKey, "optimizer state does not fit this model");
  }
}

}  // namespace lde::nn::archive
