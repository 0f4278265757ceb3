#include "lde/adapt/adapt.hpp"

#include <chrono>
#include <cmath>
#include <map>
#include <mutex>

#include "lde/core/digest.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/eval/report.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/train.hpp"
#include "methods/common.hpp"

namespace lde::adapt {

std::vector<CurriculumStage> paper_curriculum() { return {{3, 0.75}, {4, 0.5}, {3, 0.25}}; }

double curriculum_tau(const std::vector<CurriculumStage>& schedule, std::int64_t epoch) {
  if (schedule.empty()) throw UsageError("curriculum: empty schedule");
  std::int64_t end = 0;
  for (const auto& s : schedule) {
    end += s.epochs;
    if (epoch < end) return s.tau;
  }
  return schedule.back().tau;
}

SelectedLabels select_labels(std::span<const Label> labels, double tau, bool ignore_below) {
  SelectedLabels sel;
  bool weighted = false;
  for (const auto& l : labels) {
    if (!l.ignore && l.score >= tau) {
      sel.boxes.push_back(l.box);
      sel.weights.push_back(l.weight);
      weighted = weighted || l.weight != 1.0f;
    } else if (l.ignore || ignore_below) {
      sel.ignored.push_back(l.box);
    }
  }
  if (!weighted) sel.weights.clear();
  return sel;
}

void validate(const AdaptOptions& o) {
  auto fail = [](const std::string& key, const std::string& why) {
    throw ConfigError("", key, why);
  };
  if (o.epochs < 1) fail("epochs", "must be >= 1");
  if (!(o.lr > 0) || !std::isfinite(o.lr)) fail("lr", "must be a finite learning rate > 0");
  if (o.schedule.empty()) fail("curriculum", "needs at least one stage");
  for (const auto& s : o.schedule) {
    if (s.epochs < 1) fail("curriculum.epochs", "every stage needs >= 1 epoch");
    if (!(s.tau >= 0 && s.tau <= 1)) fail("curriculum.tau", "must be in [0, 1]");
  }
  if (o.st_regenerate_every < 1) fail("st_regenerate_every", "must be >= 1");
  if (o.batch_size && *o.batch_size < 1) fail("batch_size", "must be >= 1");
  if (o.max_steps < 0) fail("max_steps", "must be >= 0");
  if (!(o.max_seconds >= 0)) fail("max_seconds", "must be >= 0");
  if (o.target_mean_lwh_m) {
    for (double v : *o.target_mean_lwh_m) {
      if (!(v > 0) || !std::isfinite(v))
        fail("target_size", "every mean size must be a finite length > 0 m");
    }
  }
}

namespace {

using detail::CachedFrame;

nlohmann::ordered_json evaluate_cached(nn::Detector& detector,
                                       const std::vector<CachedFrame>& frames,
                                       const core::BevRange& range) {
  std::vector<eval::EvalFrame> ef;
  ef.reserve(frames.size());
  std::size_t n_gt = 0;
  for (const auto& f : frames) {
    eval::EvalFrame e;
    e.gt = f.gt;
    n_gt += f.gt.size();
    for (const auto& d : detector.detect(f.cloud, range)) {
      e.detections.push_back(d.box);
      e.scores.push_back(d.score);
    }
    ef.push_back(std::move(e));
  }
  eval::EvalOptions eo;
  eo.bands.clear();
  const eval::EvalResult r = eval::evaluate(ef, eo);
  nlohmann::ordered_json j;
  for (const auto& t : r.overall.thresholds) {
    j["ap" + eval::threshold_key(t.iou_threshold)] =
        t.ap ? nlohmann::json(*t.ap) : nlohmann::json();
  }
  j["frames"] = frames.size();
  j["gt"] = n_gt;
  return j;
}

void write_record(const std::filesystem::path& path, const nlohmann::ordered_json& j) {
  io::write_file_atomic(path, j.dump(2) + "\n");
}

std::filesystem::path with_suffix(const std::filesystem::path& out, const std::string& suffix) {
  auto p = out;
  p.replace_extension(suffix);
  return p;
}

nlohmann::ordered_json epoch_json(const EpochRecord& e) {
  nlohmann::ordered_json j;
  j["epoch"] = e.epoch;
  j["tau"] = e.tau;
  j["mean_loss"] = e.mean_loss;
  j["steps"] = e.steps;
  j["labels_used"] = e.labels_used;
  j["labels_ignored"] = e.labels_ignored;
  j["val"] = e.val;
  j["seconds"] = e.seconds;
  return j;
}

EpochRecord epoch_from_json(const nlohmann::json& j) {
  EpochRecord e;
  e.epoch = j.at("epoch").get<int>();
  e.tau = j.at("tau").get<double>();
  e.mean_loss = j.at("mean_loss").get<double>();
  e.steps = j.at("steps").get<std::int64_t>();
  e.labels_used = j.at("labels_used").get<std::size_t>();
  e.labels_ignored = j.at("labels_ignored").get<std::size_t>();
  e.val = j.at("val");
  e.seconds = j.at("seconds").get<double>();
  return e;
}

}  // namespace

nlohmann::ordered_json evaluate_detector(nn::Detector& detector, const core::Dataset& dataset,
                                         const std::vector<std::size_t>& indices,
                                         bool show_progress) {
  return evaluate_cached(detector, detail::cache_frames(dataset, indices, "frames", show_progress),
                         dataset.info().bev_range);
}

namespace {

/// OUT.json's header: the method, the model, the data and the options of the run.
nlohmann::ordered_json base_record(const AdaptMethod& method, const AdaptInputs& in,
                                   const AdaptOptions& o, const nn::DetectorConfig& config,
                                   std::size_t adaptation_frames, std::size_t val_frames) {
  nlohmann::ordered_json record;
  record["format"] = "lde-adapt";
  record["version"] = 1;
  record["method"] = std::string(method.name());
  record["model"] = {{"path", in.model.string()},
                     {"fnv1a64", core::file_digest(in.model)},
                     {"profile", config.name}};
  record["data"] = {{"target", in.target_name},
                    {"adaptation_frames", adaptation_frames},
                    {"val_split", o.val_split},
                    {"val_frames", val_frames}};
  nlohmann::ordered_json opt;
  opt["epochs"] = o.epochs;
  opt["optimizer"] = "adam";
  opt["lr"] = o.lr;
  opt["batch_size"] = config.train.batch_size;
  opt["seed"] = config.train.seed;
  opt["augment"] = config.train.augment.enabled;
  if (method.traits().curriculum) {
    opt["curriculum"] = o.curriculum;
    nlohmann::json sched = nlohmann::json::array();
    for (const auto& s : o.schedule) sched.push_back({{"epochs", s.epochs}, {"tau", s.tau}});
    opt["schedule"] = sched;
    opt["below_tau"] = o.ignore_below_tau ? "ignored" : "dropped";
  }
  method.record_options(opt, o);
  record["options"] = opt;
  if (in.labels) record["labels"] = in.labels->provenance;
  return record;
}

/// The epochs a resumed run has done already, from its OUT.json.
std::vector<EpochRecord> resumed_history(const std::filesystem::path& out,
                                         const std::filesystem::path& record_path,
                                         const nn::DetectorConfig& config) {
  if (!std::filesystem::exists(out)) throw UsageError("--resume: no checkpoint at " + out.string());
  nn::DetectorConfig expected = config;
  const auto ck = nn::load_checkpoint(out, &expected);
  const std::int64_t done = ck.state ? ck.state->epoch : 0;
  std::vector<EpochRecord> history;
  if (!std::filesystem::exists(record_path)) return history;
  try {
    const nlohmann::json old = nlohmann::json::parse(io::read_file(record_path));
    for (const auto& e : old.at("history")) {
      if (e.at("epoch").get<std::int64_t>() <= done) history.push_back(epoch_from_json(e));
    }
  } catch (const nlohmann::json::exception& e) {
    throw DataError(record_path.string(), "history", std::string("unreadable: ") + e.what());
  }
  return history;
}

nlohmann::ordered_json history_json(const std::vector<EpochRecord>& history) {
  nlohmann::ordered_json hist = nlohmann::ordered_json::array();
  for (const auto& h : history) hist.push_back(epoch_json(h));
  return hist;
}

}  // namespace

AdaptResult adapt_detector(const AdaptMethod& method, const AdaptInputs& in,
                           const AdaptOptions& o) {
  validate(o);
  const auto t0 = std::chrono::steady_clock::now();
  const auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  if (!in.target) throw UsageError("adapt: no target dataset");
  if (in.out.empty()) throw UsageError("adapt: no output path (--out)");
  if (in.out.extension() == ".json") {
    throw UsageError("--out " + in.out.string() +
                     ": the checkpoint's name must not end in .json (the record is OUT.json)");
  }
  if (in.model.empty()) throw UsageError("adapt: no source model (--model)");
  method.check_inputs(in);

  nn::LoadedCheckpoint source = nn::load_checkpoint(in.model);
  nn::DetectorConfig config = source.config;
  config.train.lr = o.lr;
  config.train.augment.enabled = o.augment && config.train.augment.enabled;
  if (o.seed) config.train.seed = *o.seed;
  if (o.batch_size) config.train.batch_size = *o.batch_size;
  const core::BevRange range = in.target->info().bev_range;

  const auto adapt_idx = core::split_indices(*in.target, "train", o.limit);
  if (adapt_idx.empty()) throw UsageError(in.target_name + " has no adaptation (train) frames");
  // The val split only when it is evaluated (--no-val runs on data without one).
  std::vector<std::size_t> val_idx;
  if (o.eval_each_epoch) val_idx = core::split_indices(*in.target, o.val_split, o.val_limit);

  const auto record_path = with_suffix(in.out, ".json");
  nlohmann::ordered_json record =
      base_record(method, in, o, config, adapt_idx.size(), val_idx.size());
  const RunContext run{in, o, adapt_idx, record};
  const bool fine_tunes = method.traits().fine_tunes;

  AdaptResult result;
  log().info("adapt {}: {} on {} ({} adaptation frames, {} val frames), {} epochs at lr {:g}",
             method.name(), in.model.string(), in.target_name, adapt_idx.size(), val_idx.size(),
             fine_tunes ? o.epochs : 0, o.lr);

  std::vector<CachedFrame> val_frames;
  if (o.eval_each_epoch || !fine_tunes) {
    val_frames = detail::cache_frames(*in.target, val_idx, in.target_name + " " + o.val_split,
                                      o.show_progress);
  }
  auto evaluate_model = [&](nn::PointPillars model) -> nlohmann::ordered_json {
    if (val_frames.empty()) return nullptr;
    nn::Detector det(model, o.device);
    auto j = evaluate_cached(det, val_frames, range);
    model->train();
    return j;
  };

  // --- methods without fine-tuning: one pass over the source model --------------------------
  if (!fine_tunes) {
    nn::PointPillars model = source.model;
    method.prepare(model, run);
    model->to(torch::kCPU);
    nn::save_checkpoint(in.out, model);
    EpochRecord e;
    e.val = evaluate_model(model);
    model->eval();
    e.seconds = elapsed();
    result.history.push_back(e);
    record["history"] = history_json(result.history);
    record["finished"] = true;
    write_record(record_path, record);
    result.seconds = elapsed();
    result.record = record;
    return result;
  }

  // --- fine-tuning -----------------------------------------------------------------------------
  // Resuming: the epochs already done keep their records (read before anything rewrites OUT.json).
  if (o.resume) result.history = resumed_history(in.out, record_path, config);
  const std::unique_ptr<FineTuning> data = method.fine_tuning(run);
  if (record.contains("sn")) write_record(record_path, record);  // what the method found, at once

  std::map<std::int64_t, std::pair<double, std::int64_t>> epoch_loss;  // epoch → (sum, steps)
  std::chrono::steady_clock::time_point epoch_start = std::chrono::steady_clock::now();
  double epoch_tau = 0;

  nn::TrainRunOptions ro;
  ro.epochs = o.epochs;
  ro.out = in.out;
  ro.resume = o.resume;
  ro.device = o.device;
  ro.range = data->range();
  ro.max_steps = o.max_steps;
  ro.max_seconds = o.max_seconds;
  ro.show_progress = o.show_progress;
  ro.stop = o.stop;
  ro.on_step = [&](const nn::StepReport& r) {
    auto& [sum, n] = epoch_loss[r.epoch];
    sum += r.loss;
    ++n;
  };
  ro.on_epoch_begin = [&](const nn::EpochEvent& ev) {
    epoch_start = std::chrono::steady_clock::now();
    epoch_tau = data->begin_epoch(ev);
    const auto [used, ignored] = data->counts();
    log().info("adapt {} epoch {}/{}: {} labels as targets, {} ignored{}", method.name(),
               ev.epoch + 1, o.epochs, used, ignored,
               epoch_tau > 0 ? fmt::format(" (tau_c = {:g})", epoch_tau) : "");
  };
  ro.on_epoch_end = [&](const nn::EpochEvent& ev) {
    EpochRecord e;
    e.epoch = static_cast<int>(ev.epoch + 1);
    e.tau = epoch_tau;
    const auto [sum, n] = epoch_loss[ev.epoch];
    e.steps = n;
    e.mean_loss = n ? sum / static_cast<double>(n) : 0.0;
    std::tie(e.labels_used, e.labels_ignored) = data->counts();
    e.val = evaluate_model(detail::as_pointpillars(ev.model));
    e.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - epoch_start).count();
    std::erase_if(result.history, [&](const EpochRecord& r) { return r.epoch >= e.epoch; });
    result.history.push_back(e);
    record["history"] = history_json(result.history);
    record["finished"] = e.epoch >= o.epochs;
    write_record(record_path, record);
    if (!e.val.is_null()) {
      log().info("adapt {} epoch {}/{}: loss {:.4f}, val AP@0.3/0.5 {:.1f} / {:.1f}", method.name(),
                 e.epoch, o.epochs, e.mean_loss, 100 * e.val.value("ap30", 0.0),
                 100 * e.val.value("ap50", 0.0));
    }
  };

  const nn::TrainResult tr =
      nn::train_detector(data->samples(), config, ro, o.resume ? nullptr : source.model);
  result.interrupted = tr.interrupted;
  result.steps = tr.state.step;
  result.epochs_done = tr.state.epoch;
  record["history"] = history_json(result.history);
  record["finished"] = !tr.interrupted && tr.state.epoch >= o.epochs;
  write_record(record_path, record);
  result.seconds = elapsed();
  result.record = record;
  return result;
}

}  // namespace lde::adapt
