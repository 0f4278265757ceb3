#include "lde/adapt/adapt.hpp"

#include <chrono>
#include <cmath>
#include <map>
#include <mutex>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/progress.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/eval/report.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/labels/baseline_json.hpp"
#include "lde/labels/stat_norm.hpp"
#include "lde/sim/presets.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/pillars.hpp"
#include "lde/nn/train.hpp"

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
  auto fail = [](const std::string& key, const std::string& why) { throw ConfigError("", key, why); };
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
      if (!(v > 0) || !std::isfinite(v)) fail("target_size", "every mean size must be a finite length > 0 m");
    }
  }
}

namespace {

std::string key_of(const std::string& sequence, int index) { return sequence + "/" + std::to_string(index); }

/// A frame's learner cloud and ground truth, read once.
struct CachedFrame {
  std::string sequence;
  int index = 0;
  core::PointCloud cloud;
  std::vector<core::Box3D> gt;
};

std::vector<CachedFrame> cache_frames(const core::Dataset& dataset, const std::vector<std::size_t>& indices,
                                      const std::string& what, bool show_progress) {
  eval::GroundTruthOptions gt;
  gt.range = dataset.info().bev_range;
  std::vector<CachedFrame> out;
  out.reserve(indices.size());
  Progress progress("reading " + what, indices.size(),
                    ProgressOptions{show_progress ? ProgressOptions::Mode::automatic : ProgressOptions::Mode::silent});
  for (const std::size_t i : indices) {
    const core::Frame f = dataset.frame(i);
    if (f.agents.empty()) throw DataError(dataset.info().name, key_of(f.sequence, f.index), "frame has no learner");
    out.push_back({f.sequence, f.index, f.learner().cloud, eval::learner_ground_truth(f, gt)});
    progress.advance();
  }
  progress.finish();
  return out;
}

nlohmann::ordered_json evaluate_cached(nn::Detector& detector, const std::vector<CachedFrame>& frames,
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
    j["ap" + eval::threshold_key(t.iou_threshold)] = t.ap ? nlohmann::json(*t.ap) : nlohmann::json();
  }
  j["frames"] = frames.size();
  j["gt"] = n_gt;
  return j;
}

/// The adaptation split with the labels of the current epoch: a label is a target when it is
/// not flagged `ignore` and its score is ≥ τ_c; below τ_c it is ignored (or dropped).
class AdaptSamples : public nn::SampleSource {
 public:
  explicit AdaptSamples(std::vector<CachedFrame> frames) : frames_(std::move(frames)) {
    for (std::size_t i = 0; i < frames_.size(); ++i) by_key_[key_of(frames_[i].sequence, frames_[i].index)] = i;
    labels_.resize(frames_.size());
  }
  std::size_t size() const override { return frames_.size(); }

  /// Takes the labels of `set` for these frames (frames absent from the set have no labels).
  /// Returns how many of the set's frames are not among these frames.
  std::size_t set_labels(const LabelSet& set) {
    for (auto& l : labels_) l.clear();
    std::size_t unmatched = 0;
    for (const auto& f : set.frames) {
      auto it = by_key_.find(key_of(f.sequence, f.index));
      if (it == by_key_.end()) {
        ++unmatched;
        continue;
      }
      labels_[it->second] = f.labels;
    }
    return unmatched;
  }
  /// The epoch's selection (called between epochs: no loader is running).
  void select(double tau, bool ignore_below) {
    tau_ = tau;
    ignore_below_ = ignore_below;
  }
  /// Labels used as targets / ignored under the current selection.
  std::pair<std::size_t, std::size_t> counts() const {
    std::size_t used = 0, ignored = 0;
    for (const auto& ls : labels_) {
      const SelectedLabels sel = select_labels(ls, tau_, ignore_below_);
      used += sel.boxes.size();
      ignored += sel.ignored.size();
    }
    return {used, ignored};
  }
  nn::TrainSample sample(std::size_t i) const override {
    const CachedFrame& f = frames_.at(i);
    nn::TrainSample s;
    s.cloud = f.cloud;
    s.key = key_of(f.sequence, f.index);
    SelectedLabels sel = select_labels(labels_[i], tau_, ignore_below_);
    s.boxes = std::move(sel.boxes);
    s.weights = std::move(sel.weights);
    s.ignored = std::move(sel.ignored);
    return s;
  }

 private:
  std::vector<CachedFrame> frames_;
  std::map<std::string, std::size_t> by_key_;
  std::vector<std::vector<Label>> labels_;
  double tau_ = 0;
  bool ignore_below_ = true;
};

/// SN (Wang et al. 2020): the source frames with every ground-truth box resized by the target −
/// source mean size and the points inside moved with it (labels::normalize_sizes), read once.
class NormalizedSourceSamples : public nn::SampleSource {
 public:
  NormalizedSourceSamples(const core::Dataset& source, const std::vector<std::size_t>& indices,
                          const std::array<double, 3>& target_mean, bool show_progress,
                          nlohmann::ordered_json& record) {
    const auto frames = cache_frames(source, indices, "source frames", show_progress);
    std::vector<core::Box3D> all;
    for (const auto& f : frames) all.insert(all.end(), f.gt.begin(), f.gt.end());
    if (all.empty()) throw DataError(source.info().name, "train", "SN: the source split has no labelled vehicle");
    const Eigen::Vector3d src = labels::mean_size_lwh(all);
    labels::StatNormOptions o;
    o.delta_l_m = target_mean[0] - src.x();
    o.delta_w_m = target_mean[1] - src.y();
    o.delta_h_m = target_mean[2] - src.z();
    record = {{"source_mean_lwh_m", {src.x(), src.y(), src.z()}},
              {"target_mean_lwh_m", {target_mean[0], target_mean[1], target_mean[2]}},
              {"delta_lwh_m", {o.delta_l_m, o.delta_w_m, o.delta_h_m}},
              {"options", labels::to_json(o)},
              {"source_frames", frames.size()}};
    log().info("sn: source mean {:.2f} x {:.2f} x {:.2f} m, target {:.2f} x {:.2f} x {:.2f} m: boxes and their points "
               "resized by {:+.2f} / {:+.2f} / {:+.2f} m", src.x(), src.y(), src.z(), target_mean[0], target_mean[1],
               target_mean[2], o.delta_l_m, o.delta_w_m, o.delta_h_m);
    samples_.reserve(frames.size());
    for (const auto& f : frames) {
      labels::StatNormResult r;
      try {
        r = labels::normalize_sizes(f.gt, f.cloud, o);
      } catch (const DataError& e) {
        throw DataError(source.info().name, key_of(f.sequence, f.index) + "." + e.field(), e.what());
      }
      nn::TrainSample s;
      s.cloud = std::move(r.cloud);
      s.boxes = std::move(r.boxes);
      s.key = key_of(f.sequence, f.index);
      samples_.push_back(std::move(s));
    }
  }
  std::size_t size() const override { return samples_.size(); }
  nn::TrainSample sample(std::size_t i) const override { return samples_.at(i); }
  std::size_t boxes() const {
    std::size_t n = 0;
    for (const auto& s : samples_) n += s.boxes.size();
    return n;
  }

 private:
  std::vector<nn::TrainSample> samples_;
};

/// The target domain's mean vehicle size: given, or the simulator preset's statistics.
std::array<double, 3> target_mean_size(const core::Dataset& target, const AdaptOptions& o) {
  if (o.target_mean_lwh_m) return *o.target_mean_lwh_m;
  const std::string domain = target.info().domain;
  for (const auto& name : sim::preset_names()) {
    if (name == domain) return sim::mean_vehicle_size(sim::preset(name));
  }
  throw UsageError("--method sn: the target domain '" + domain +
                   "' has no size statistics here; give them with --target-size L,W,H");
}

nn::PointPillars as_pointpillars(torch::nn::Module* m) {
  auto impl = std::dynamic_pointer_cast<nn::PointPillarsImpl>(m->shared_from_this());
  if (!impl) throw Error("adapt: the trained module is not a PointPillars");
  return nn::PointPillars(impl);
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

/// AdaBN (Li et al. 2016): BN statistics as the exact average over the adaptation frames, in train
/// mode without gradients, batches of the profile's size; the model is left in eval mode.
void recompute_batchnorm(nn::PointPillars& model, const std::vector<CachedFrame>& frames,
                         const core::BevRange& range, int batch_size, const torch::Device& device,
                         bool show_progress) {
  const auto& config = model->config();
  const nn::BevGrid grid = nn::pillar_grid(range, config);
  model->to(device);
  Progress progress("adabn", frames.size(),
                    ProgressOptions{show_progress ? ProgressOptions::Mode::automatic : ProgressOptions::Mode::silent});
  const int layers = nn::recompute_batchnorm(*model, [&] {
    for (std::size_t b = 0; b < frames.size(); b += static_cast<std::size_t>(batch_size)) {
      std::vector<nn::Pillars> pillars;
      for (std::size_t i = b; i < std::min(frames.size(), b + batch_size); ++i) {
        pillars.push_back(nn::pillarize(frames[i].cloud, grid, config.pillar));
      }
      (void)model->forward(nn::collate(pillars).to(device));
      progress.advance(pillars.size());
    }
  });
  progress.finish();
  log().info("adabn: the statistics of {} BatchNorm layers averaged over {} frames", layers, frames.size());
  model->eval();
}

}  // namespace

nlohmann::ordered_json evaluate_detector(nn::Detector& detector, const core::Dataset& dataset,
                                         const std::vector<std::size_t>& indices, bool show_progress) {
  return evaluate_cached(detector, cache_frames(dataset, indices, "frames", show_progress),
                         dataset.info().bev_range);
}

AdaptResult adapt_detector(Method method, const AdaptInputs& in, const AdaptOptions& o) {
  validate(o);
  const auto t0 = std::chrono::steady_clock::now();
  const auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  if (!in.target) throw UsageError("adapt: no target dataset");
  if (in.out.empty()) throw UsageError("adapt: no output path (--out)");
  if (in.out.extension() == ".json") {
    throw UsageError("--out " + in.out.string() + ": the checkpoint's name must not end in .json (the record is OUT.json)");
  }
  if (in.model.empty()) throw UsageError("adapt: no source model (--model)");
  if (uses_target_labels(method) && method != Method::st && !in.labels) {
    throw UsageError("--method " + std::string(to_string(method)) + " needs its label set");
  }
  if (method == Method::sn && !in.source) throw UsageError("--method sn needs --source-data (the source domain)");

  nn::LoadedCheckpoint source = nn::load_checkpoint(in.model);
  nn::DetectorConfig config = source.config;
  config.train.lr = o.lr;
  config.train.augment.enabled = o.augment && config.train.augment.enabled;
  if (o.seed) config.train.seed = *o.seed;
  if (o.batch_size) config.train.batch_size = *o.batch_size;
  const core::BevRange range = in.target->info().bev_range;

  auto adapt_idx = in.target->split("train");
  if (o.limit > 0 && adapt_idx.size() > o.limit) adapt_idx.resize(o.limit);
  if (adapt_idx.empty()) throw UsageError(in.target_name + " has no adaptation (train) frames");
  // The val split only when it is evaluated (--no-val runs on data without one).
  std::vector<std::size_t> val_idx;
  if (o.eval_each_epoch) val_idx = in.target->split(o.val_split);
  if (o.val_limit > 0 && val_idx.size() > o.val_limit) val_idx.resize(o.val_limit);

  const auto record_path = with_suffix(in.out, ".json");
  nlohmann::ordered_json record;
  record["format"] = "lde-adapt";
  record["version"] = 1;
  record["method"] = std::string(to_string(method));
  record["model"] = {{"path", in.model.string()}, {"fnv1a64", file_digest(in.model)}, {"profile", config.name}};
  record["data"] = {{"target", in.target_name}, {"adaptation_frames", adapt_idx.size()},
                    {"val_split", o.val_split}, {"val_frames", val_idx.size()}};
  nlohmann::ordered_json opt;
  opt["epochs"] = o.epochs;
  opt["optimizer"] = "adam";
  opt["lr"] = o.lr;
  opt["batch_size"] = config.train.batch_size;
  opt["seed"] = config.train.seed;
  opt["augment"] = config.train.augment.enabled;
  if (method == Method::lde || method == Method::lde_full) {
    opt["curriculum"] = o.curriculum;
    nlohmann::json sched = nlohmann::json::array();
    for (const auto& s : o.schedule) sched.push_back({{"epochs", s.epochs}, {"tau", s.tau}});
    opt["schedule"] = sched;
    opt["below_tau"] = o.ignore_below_tau ? "ignored" : "dropped";
  }
  if (method == Method::st) opt["st_regenerate_every"] = o.st_regenerate_every;
  record["options"] = opt;
  if (in.labels) record["labels"] = in.labels->provenance;

  AdaptResult result;
  log().info("adapt {}: {} on {} ({} adaptation frames, {} val frames), {} epochs at lr {:g}",
             to_string(method), in.model.string(), in.target_name, adapt_idx.size(), val_idx.size(),
             fine_tunes(method) ? o.epochs : 0, o.lr);

  std::vector<CachedFrame> val_frames;
  if (o.eval_each_epoch || !fine_tunes(method)) {
    val_frames = cache_frames(*in.target, val_idx, in.target_name + " " + o.val_split, o.show_progress);
  }
  auto evaluate_model = [&](nn::PointPillars model) -> nlohmann::ordered_json {
    if (val_frames.empty()) return nullptr;
    nn::Detector det(model, o.device);
    auto j = evaluate_cached(det, val_frames, range);
    model->train();
    return j;
  };

  // --- methods without fine-tuning ------------------------------------------------------------
  if (!fine_tunes(method)) {
    nn::PointPillars model = source.model;
    if (method == Method::adabn) {
      const auto frames = cache_frames(*in.target, adapt_idx, in.target_name + " adaptation", o.show_progress);
      recompute_batchnorm(model, frames, range, config.train.batch_size, o.device, o.show_progress);
    }
    model->to(torch::kCPU);
    nn::save_checkpoint(in.out, model);
    EpochRecord e;
    e.val = evaluate_model(model);
    model->eval();
    e.seconds = elapsed();
    result.history.push_back(e);
    record["history"] = nlohmann::ordered_json::array({epoch_json(e)});
    record["finished"] = true;
    write_record(record_path, record);
    result.seconds = elapsed();
    result.record = record;
    return result;
  }

  // --- fine-tuning -----------------------------------------------------------------------------
  std::unique_ptr<NormalizedSourceSamples> sn_samples;
  if (method == Method::sn) {
    auto src_idx = in.source->split(o.source_split);
    if (o.source_limit > 0 && src_idx.size() > o.source_limit) src_idx.resize(o.source_limit);
    nlohmann::ordered_json sn_record;
    sn_samples = std::make_unique<NormalizedSourceSamples>(*in.source, src_idx, target_mean_size(*in.target, o),
                                                           o.show_progress, sn_record);
    sn_record["source"] = in.source_name;
    sn_record["source_split"] = o.source_split;
    record["sn"] = sn_record;
    write_record(record_path, record);
  }
  AdaptSamples samples(method == Method::sn
                           ? std::vector<CachedFrame>{}
                           : cache_frames(*in.target, adapt_idx, in.target_name + " adaptation", o.show_progress));
  if (in.labels) {
    const std::size_t unmatched = samples.set_labels(*in.labels);
    if (unmatched == in.labels->frames.size() && !in.labels->frames.empty()) {
      throw DataError("labels", "frames", "none of the label set's frames is in " + in.target_name + " train");
    }
  }

  // Resuming: the epochs already done keep their records.
  if (o.resume) {
    if (!std::filesystem::exists(in.out)) throw UsageError("--resume: no checkpoint at " + in.out.string());
    const auto ck = nn::load_checkpoint(in.out, &config);
    const std::int64_t done = ck.state ? ck.state->epoch : 0;
    if (std::filesystem::exists(record_path)) {
      nlohmann::json old;
      try {
        old = nlohmann::json::parse(io::read_file(record_path));
        for (const auto& e : old.at("history")) {
          if (e.at("epoch").get<std::int64_t>() <= done) result.history.push_back(epoch_from_json(e));
        }
      } catch (const nlohmann::json::exception& e) {
        throw DataError(record_path.string(), "history", std::string("unreadable: ") + e.what());
      }
    }
  }

  // Self-training state: the labels in use and the epoch they were made at.
  const auto st_path = with_suffix(in.out, ".st.json");
  std::int64_t st_generated_at = -1;
  const LabelOptions& st_options = o.st_labels;

  std::map<std::int64_t, std::pair<double, std::int64_t>> epoch_loss;  // epoch → (sum, steps)
  std::chrono::steady_clock::time_point epoch_start = std::chrono::steady_clock::now();
  double epoch_tau = 0;

  nn::TrainRunOptions ro;
  ro.epochs = o.epochs;
  ro.out = in.out;
  ro.resume = o.resume;
  ro.device = o.device;
  ro.range = range;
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
    if (method == Method::st) {
      const std::int64_t g = ev.epoch - ev.epoch % o.st_regenerate_every;
      if (st_generated_at != g) {
        // The labels of epochs [0, every) are the source model's (in.labels, made again by a
        // resumed run: deterministic); later ones are regenerated at the first step of epoch g and
        // kept in OUT.st.json, the previous regeneration in OUT.st.prev.json: a kill after the
        // new file is written but before the next checkpoint resumes with the previous one.
        const auto prev_path = with_suffix(in.out, ".st.prev.json");
        if (g == 0 && in.labels) {
          samples.set_labels(*in.labels);
        } else if (ev.epoch == g && ev.step_in_epoch == 0) {
          log().info("st: regenerating the labels from the current model (epoch {})", ev.epoch + 1);
          nn::Detector det(as_pointpillars(ev.model), o.device);
          LabelSet st = self_training_labels(det, *in.target, adapt_idx, st_options, o.show_progress);
          ev.model->train();
          st.provenance = {{"method", "st"}, {"regenerated_at_epoch", g}};
          std::error_code ec;
          if (std::filesystem::exists(st_path)) std::filesystem::rename(st_path, prev_path, ec);
          write_label_set(st, st_path);
          samples.set_labels(st);
        } else {
          std::optional<LabelSet> found;
          for (const auto& p : {st_path, prev_path}) {
            if (!std::filesystem::exists(p)) continue;
            LabelSet st = read_label_set(p);
            if (st.provenance.value("regenerated_at_epoch", std::int64_t{-1}) == g) {
              found = std::move(st);
              break;
            }
          }
          if (!found) {
            throw DataError(st_path.string(), "provenance.regenerated_at_epoch",
                            "--resume: neither it nor " + prev_path.filename().string() +
                                " holds the self-training labels of epoch " + std::to_string(g + 1));
          }
          samples.set_labels(*found);
        }
        st_generated_at = g;
      }
      epoch_tau = 0;
    } else if ((method == Method::lde || method == Method::lde_full) && o.curriculum) {
      epoch_tau = curriculum_tau(o.schedule, ev.epoch);
    } else {
      epoch_tau = 0;  // the label set's own threshold (τ = 0.25 for the CP methods)
    }
    samples.select(epoch_tau, o.ignore_below_tau);
    if (sn_samples) return;
    const auto [used, ignored] = samples.counts();
    log().info("adapt {} epoch {}/{}: {} labels as targets, {} ignored{}", to_string(method), ev.epoch + 1,
               o.epochs, used, ignored, epoch_tau > 0 ? fmt::format(" (tau_c = {:g})", epoch_tau) : "");
  };
  ro.on_epoch_end = [&](const nn::EpochEvent& ev) {
    EpochRecord e;
    e.epoch = static_cast<int>(ev.epoch + 1);
    e.tau = epoch_tau;
    const auto [sum, n] = epoch_loss[ev.epoch];
    e.steps = n;
    e.mean_loss = n ? sum / static_cast<double>(n) : 0.0;
    std::tie(e.labels_used, e.labels_ignored) = samples.counts();
    if (sn_samples) e.labels_used = sn_samples->boxes();
    e.val = evaluate_model(as_pointpillars(ev.model));
    e.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - epoch_start).count();
    std::erase_if(result.history, [&](const EpochRecord& r) { return r.epoch >= e.epoch; });
    result.history.push_back(e);
    nlohmann::ordered_json hist = nlohmann::ordered_json::array();
    for (const auto& h : result.history) hist.push_back(epoch_json(h));
    record["history"] = hist;
    record["finished"] = e.epoch >= o.epochs;
    write_record(record_path, record);
    if (!e.val.is_null()) {
      log().info("adapt {} epoch {}/{}: loss {:.4f}, val AP@0.3/0.5 {:.1f} / {:.1f}", to_string(method), e.epoch,
                 o.epochs, e.mean_loss, 100 * e.val.value("ap30", 0.0), 100 * e.val.value("ap50", 0.0));
    }
  };

  if (sn_samples) ro.range = in.source->info().bev_range;  // SN trains on the source frames
  const nn::SampleSource& train_samples = sn_samples ? static_cast<const nn::SampleSource&>(*sn_samples)
                                                     : static_cast<const nn::SampleSource&>(samples);
  const nn::TrainResult tr = nn::train_detector(train_samples, config, ro, o.resume ? nullptr : source.model);
  result.interrupted = tr.interrupted;
  result.steps = tr.state.step;
  result.epochs_done = tr.state.epoch;
  nlohmann::ordered_json hist = nlohmann::ordered_json::array();
  for (const auto& h : result.history) hist.push_back(epoch_json(h));
  record["history"] = hist;
  record["finished"] = !tr.interrupted && tr.state.epoch >= o.epochs;
  write_record(record_path, record);
  result.seconds = elapsed();
  result.record = record;
  return result;
}

}  // namespace lde::adapt
