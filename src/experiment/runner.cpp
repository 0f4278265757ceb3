#include "lde/experiment/runner.hpp"

#include <fmt/format.h>
#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <chrono>
#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <numeric>
#include <optional>
#include <set>

#include "lde/adapt/adapt.hpp"
#include "lde/adapt/labels.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/bootstrap.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/experiment/report.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/detections.hpp"
#include "lde/io/native.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/cp_train.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/train.hpp"
#include "lde/sim/sim_dataset.hpp"
#include "lde/viz/bev.hpp"
#include "slurm.hpp"

namespace lde::experiment {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;
using adapt::Method;

constexpr int kStoreVersion = 1;

// Thrown by a stage that stopped at a checkpoint (time box, Ctrl-C): the run ends resumably.
struct Stopped {
  std::string why;
};

std::string digest(const json& j) { return adapt::json_digest(nlohmann::json::parse(j.dump())); }

json read_json(const fs::path& p) {
  std::ifstream in(p);
  if (!in) throw IoError(p.string(), "cannot be read");
  try {
    return json::parse(in);
  } catch (const json::exception& e) {
    throw DataError(p.string(), "(file)", std::string("not valid JSON: ") + e.what());
  }
}

std::string pct(double v) { return fmt::format("{:.1f}", 100 * v); }

// ---------------------------------------------------------------------------------------------
// The artefact store: OUT/store/<kind>/<key>/ with done.json written last.

class Store {
 public:
  explicit Store(fs::path root) : root_(std::move(root)) {}
  const fs::path& root() const { return root_; }
  fs::path dir(const std::string& kind, const std::string& key) const { return root_ / kind / key; }

  /// done.json exists and every file it lists has its size and checksum. A corrupt stage is
  /// removed (so it is recomputed) with a warning. Only a positive answer is remembered: a stage
  /// that is not complete now may be completed by a worker process (--jobs, Slurm).
  bool complete(const std::string& kind, const std::string& key) {
    const std::string id = kind + "/" + key;
    if (auto it = verified_.find(id); it != verified_.end()) return it->second;
    const fs::path d = dir(kind, key);
    const fs::path done = d / "done.json";
    if (!fs::exists(done)) return false;
    std::string problem;
    try {
      const json j = read_json(done);
      for (const auto& [name, f] : j.at("files").items()) {
        const fs::path p = d / name;
        std::error_code ec;
        const auto size = fs::file_size(p, ec);
        if (ec) {
          problem = name + " is missing";
        } else if (size != f.at("bytes").get<std::uintmax_t>()) {
          problem = fmt::format("{} has {} bytes, {} recorded", name, size, f.at("bytes").get<std::uintmax_t>());
        } else if (adapt::file_digest(p) != f.at("fnv1a64").get<std::string>()) {
          problem = name + " does not match its checksum";
        }
        if (!problem.empty()) break;
      }
    } catch (const std::exception& e) {
      problem = std::string("done.json unreadable: ") + e.what();
    }
    if (!problem.empty()) {
      log().warn("cached {} is corrupt ({}): recomputing it", id, problem);
      std::error_code ec;
      fs::remove_all(d, ec);
      return false;
    }
    return verified_[id] = true;
  }

  void finish(const std::string& kind, const std::string& key, const std::vector<std::string>& files,
              const json& what) {
    const fs::path d = dir(kind, key);
    json j;
    j["store_version"] = kStoreVersion;
    j["kind"] = kind;
    j["key"] = key;
    j["what"] = what;
    for (const auto& name : files) {
      const fs::path p = d / name;
      j["files"][name] = {{"bytes", fs::file_size(p)}, {"fnv1a64", adapt::file_digest(p)}};
    }
    io::write_file_atomic(d / "done.json", j.dump(2) + "\n");
    verified_[kind + "/" + key] = true;
  }

 private:
  fs::path root_;
  std::map<std::string, bool> verified_;
};

// ---------------------------------------------------------------------------------------------

struct Stage {
  std::string kind, key, name;
  json what;               // the inputs the key hashes (kept in done.json)
  double estimate_s = 0;
  fs::path shipped;        // the artefact is this file of models/ (no run)
  std::string partial;     // a file whose presence means a checkpoint to resume
  std::function<std::vector<std::string>(const fs::path& dir)> run;
  std::vector<int> deps;   // the stages whose keys `what` names: its inputs (set by Runner::add)
};

/// Every string value anywhere in `j`.
void strings_of(const json& j, std::vector<std::string>& out) {
  if (j.is_string()) {
    out.push_back(j.get<std::string>());
  } else if (j.is_structured()) {
    for (const auto& v : j) strings_of(v, out);
  }
}

/// What an adaptation run varies beyond method, setup and seed (Tables III–V).
struct Variant {
  std::string sharing;                 // empty: the method's
  double budget_ms = 300;
  double tau = 0.25;
  std::array<double, 2> eps{0.95, 0.8};
  std::optional<bool> fov;             // unset: the method's
  bool curriculum = true;
  std::optional<double> lr;            // unset: the config's adapt.lr
};

struct Run {
  std::string domain, setup;
  Method method = Method::pretrained;
  std::uint64_t seed = 0;
  Variant variant;
  int labels = -1, adapt = -1, eval = -1;  // stage indices
};

struct RunResult {
  bool done = false;
  double ap30 = 0, ap50 = 0, ap70 = 0;
  std::vector<eval::MatchedFrame> matched;  // test frames in split order (thresholds 0.3, 0.5)
  json curve = json::array();              // val AP per epoch
  std::optional<double> val50;             // val AP@0.5 of the last epoch (the evaluated model)
  json labels;  // label quality and sharing of its label set (null when none)
};

double stage_rate(const std::string& profile, double tiny, double quick, double paper) {
  return profile == "tiny" ? tiny : profile == "paper" ? paper : quick;
}

class Runner {
 public:
  Runner(const ExperimentConfig& c, const RunOptions& o)
      : c_(c), o_(o), store_(o.out / "store"), t0_(std::chrono::steady_clock::now()) {
    profile_ = nn::load_profile(c.profile);
    profile_digest_ = digest(json(nn::to_yaml(profile_)));
    load_manifest();
    plan();
  }

  RunSummary execute();
  /// RunOptions::only_stage: the one stage, its inputs complete.
  RunSummary execute_one(const std::string& id);
  /// RunOptions::Executor::slurm: submits the stages to run as jobs; returns when submitted.
  RunSummary submit_slurm();
  /// RunOptions::jobs > 1: the stages in worker processes, up to `jobs` at a time, each once its
  /// inputs are complete.
  RunSummary execute_parallel();

 private:
  // --- planning --------------------------------------------------------------------------------
  void load_manifest();
  int add(Stage s);
  int data_stage(const SimData& d);
  json source_recipe(const std::string& setup) const;
  int source_stage(const std::string& setup);
  int cp_stage();
  int labels_stage(const Run& r);
  int run_index(Run r);
  void plan();
  std::string state_of(const Stage& s);
  /// Adaptation frames of a domain's data stage (for estimates).
  double train_frames(int data) const {
    const json& w = stages_[data].what;
    const double n = 0.8 * w["sequences"].get<double>() * w["frames"].get<double>();
    return c_.adapt.limit ? std::min<double>(n, c_.adapt.limit) : n;
  }

  // --- running ---------------------------------------------------------------------------------
  const core::Dataset& dataset(int data_stage);
  fs::path artefact(int stage, const char* file) const {
    const Stage& s = stages_[stage];
    return s.shipped.empty() ? store_.dir(s.kind, s.key) / file : s.shipped;
  }
  double remaining_s() const {
    if (o_.max_seconds <= 0) return 0;
    const double left = o_.max_seconds - elapsed();
    if (left <= 0) throw Stopped{"time box"};
    return left;
  }
  double elapsed() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  }
  void check_stop() const {
    if (o_.stop && o_.stop->load()) throw Stopped{"interrupted"};
  }
  void stopped_if(nn::StopReason r) const {
    if (r == nn::StopReason::time_box) throw Stopped{"time box"};
    if (r == nn::StopReason::stop_requested) throw Stopped{"interrupted"};
  }

  /// Runs stage `i` into its store directory and records it complete (Stopped propagates).
  void run_stage(Stage& s);
  /// `lde experiment` with this run's config, store and options, for a worker or a Slurm job.
  std::vector<std::string> worker_command(int threads) const;
  std::vector<PlannedStage> planned();

  // --- outputs ---------------------------------------------------------------------------------
  RunResult result_of(int run);
  std::vector<Table> tables(std::map<int, RunResult>& results, json& intervals);
  void write_outputs(bool complete, RunSummary& summary);

  const ExperimentConfig& c_;
  RunOptions o_;
  Store store_;
  std::chrono::steady_clock::time_point t0_;
  nn::DetectorConfig profile_;
  std::string profile_digest_;
  json manifest_ = json::array();
  fs::path models_dir_;

  std::vector<Stage> stages_;
  std::map<std::string, int> by_id_;  // kind/key -> stage
  std::map<std::string, int> by_key_;  // key -> stage
  std::map<std::string, int> data_of_domain_;
  std::map<std::string, int> setup_stage_;
  int cp_stage_ = -1;
  int source_data_ = -1;
  int cp_data_ = -1;
  std::vector<Run> runs_;
  std::map<int, int> run_of_eval_;
  std::map<int, std::unique_ptr<core::Dataset>> datasets_;
  std::map<std::string, std::vector<std::string>> clusters_;  // domain -> sequence of each test frame

  // Rows of the tables: run indices per cell.
  std::map<std::tuple<std::string, std::string, Method>, std::vector<int>> table1_;
  std::map<std::string, std::vector<int>> ablation_;  // "fs,fov,ccl" -> runs
  std::map<std::pair<std::string, double>, std::vector<int>> budget_;
  std::map<std::tuple<double, double, double>, std::vector<int>> tau_eps_;
  std::map<std::pair<Method, double>, std::vector<int>> lr_;
};

void Runner::load_manifest() {
  models_dir_ = o_.models_dir.empty() ? c_.file.parent_path() / ".." / ".." / "models" : o_.models_dir;
  const fs::path m = models_dir_ / "manifest.json";
  if (!fs::exists(m)) {
    log().debug("no shipped models ({} not found)", m.string());
    return;
  }
  const json j = read_json(m);
  if (!j.contains("models") || !j["models"].is_array()) throw DataError(m.string(), "models", "must be a list");
  manifest_ = j["models"];
}

int Runner::add(Stage s) {
  const std::string id = s.kind + "/" + s.key;
  if (auto it = by_id_.find(id); it != by_id_.end()) return it->second;
  // Its inputs: a stage's `what` names each input by key (and is planned after them).
  std::vector<std::string> strings;
  strings_of(s.what, strings);
  for (const auto& v : strings) {
    if (auto it = by_key_.find(v); it != by_key_.end() &&
        std::find(s.deps.begin(), s.deps.end(), it->second) == s.deps.end())
      s.deps.push_back(it->second);
  }
  stages_.push_back(std::move(s));
  const int i = static_cast<int>(stages_.size()) - 1;
  by_key_[stages_[i].key] = i;
  return by_id_[id] = i;
}

int Runner::data_stage(const SimData& d) {
  sim::SimOptions so = sim::default_options(d.preset, d.seed);
  if (d.sequences > 0) so.sequences = d.sequences;
  if (d.frames > 0) so.frames_per_sequence = d.frames;
  Stage s;
  s.kind = "data";
  s.what = {{"preset", so.preset}, {"seed", so.seed}, {"sequences", so.sequences}, {"frames", so.frames_per_sequence},
            {"noise", so.noise}};
  s.key = digest(s.what);
  s.name = fmt::format("simulate {} seed {} ({} sequences × {} frames)", so.preset, so.seed, so.sequences,
                       so.frames_per_sequence);
  s.estimate_s = 0.06 * so.sequences * so.frames_per_sequence;  // measured: 120 v2xsim frames in 7 s
  s.run = [this, so](const fs::path& dir) -> std::vector<std::string> {
    sim::SimOptions opt = so;
    opt.threads = o_.threads;
    const sim::SimDataset ds(opt);
    io::NativeWriteOptions w;
    w.overwrite = true;
    for (const auto& [k, v] : ds.attributes()) w.attributes[k] = v;
    w.progress.mode = o_.show_progress ? ProgressOptions::Mode::automatic : ProgressOptions::Mode::silent;
    io::write_native_dataset(ds, dir / "data", w);
    return {"data/dataset.yaml"};
  };
  return add(std::move(s));
}

json Runner::source_recipe(const std::string& setup) const {
  std::int64_t steps = 0;
  for (const auto& [name, st] : c_.source.setups)
    if (name == setup) steps = st;
  sim::SimOptions so = sim::default_options(c_.source.data.preset, c_.source.data.seed);
  if (c_.source.data.sequences > 0) so.sequences = c_.source.data.sequences;
  if (c_.source.data.frames > 0) so.frames_per_sequence = c_.source.data.frames;
  return {{"kind", "pointpillars"},
          {"profile", c_.profile},
          {"profile_fnv1a64", profile_digest_},
          {"data", {{"preset", so.preset}, {"seed", so.seed}, {"sequences", so.sequences}, {"frames", so.frames_per_sequence}}},
          {"split", "train"},
          {"epochs", c_.source.epochs},
          {"steps", steps}};
}

std::string Runner::state_of(const Stage& s) {
  if (!s.shipped.empty()) return "shipped";
  if (store_.complete(s.kind, s.key)) return "cached";
  if (!s.partial.empty() && fs::exists(store_.dir(s.kind, s.key) / s.partial)) return "partial";
  return "to run";
}

int Runner::source_stage(const std::string& setup) {
  if (auto it = setup_stage_.find(setup); it != setup_stage_.end()) return it->second;
  const json recipe = source_recipe(setup);
  Stage s;
  s.kind = "source";
  s.what = recipe;
  if (o_.retrain) s.what["retrain"] = true;  // a model of our own, never mixed with a shipped one
  s.key = digest(s.what);
  s.name = fmt::format("source detector {} ({} steps of {})", setup, recipe["steps"].get<std::int64_t>(), c_.profile);
  if (!o_.retrain) {
    for (const auto& m : manifest_) {
      if (m.value("recipe", json()) != recipe) continue;
      const fs::path f = models_dir_ / m.at("file").get<std::string>();
      if (fs::exists(f) && adapt::file_digest(f) == m.value("fnv1a64", "")) {
        s.shipped = f;
      } else {
        log().warn("shipped model {} is missing or does not match its checksum: training it", f.string());
      }
    }
  }
  if (s.shipped.empty()) {
    if (source_data_ < 0) source_data_ = data_stage(c_.source.data);
    log().debug("no shipped model for recipe {}", recipe.dump());
    const std::int64_t steps = recipe["steps"].get<std::int64_t>();
    s.estimate_s = steps * stage_rate(c_.profile, 0.03, 0.15, 3.6);
    json run_id = s.what;
    run_id.erase("steps");
    const fs::path work = store_.root() / "source-run" / digest(run_id) / "model.pt";
    const int data = source_data_;
    // Inputs its options name by recipe, not by key: its data, and the setups planned before it
    // that continue the same training run (they share `work`, so they must not run side by side).
    s.deps.push_back(data);
    for (const auto& [other, j] : setup_stage_)
      if (stages_[j].shipped.empty() && stages_[j].kind == "source") s.deps.push_back(j);
    s.run = [this, data, steps, work](const fs::path& dir) -> std::vector<std::string> {
      std::error_code ec;
      if (fs::exists(work)) {
        const auto ck = nn::load_checkpoint(work);
        if (!ck.state || ck.state->step > steps) fs::remove(work, ec);  // past this setup: start over
      }
      fs::create_directories(work.parent_path());
      nn::DetectorConfig config = profile_;
      config.pillar.threads = o_.threads;
      const core::Dataset& ds = dataset(data);
      eval::GroundTruthOptions gt;
      gt.range = ds.info().bev_range;
      const nn::DatasetSamples samples(ds, "train", 0, gt);
      nn::TrainRunOptions run;
      run.epochs = c_.source.epochs;
      run.out = work;
      run.resume = fs::exists(work);
      run.device = o_.device;
      run.range = gt.range;
      run.max_steps = steps;
      run.max_seconds = remaining_s();
      run.show_progress = o_.show_progress;
      run.stop = o_.stop;
      const nn::TrainResult r = nn::train_detector(samples, config, run);
      stopped_if(r.stop);
      fs::copy_file(work, dir / "model.pt", fs::copy_options::overwrite_existing);
      return {"model.pt"};
    };
  }
  const int i = add(std::move(s));
  setup_stage_[setup] = i;
  return i;
}

int Runner::cp_stage() {
  if (cp_stage_ >= 0) return cp_stage_;
  const json init = source_recipe(c_.cp.init_setup);
  sim::SimOptions so = sim::default_options(c_.cp.data.preset, c_.cp.data.seed);
  if (c_.cp.data.sequences > 0) so.sequences = c_.cp.data.sequences;
  if (c_.cp.data.frames > 0) so.frames_per_sequence = c_.cp.data.frames;
  json recipe{{"kind", "cp"},
              {"profile", c_.profile},
              {"profile_fnv1a64", profile_digest_},
              {"data", {{"preset", so.preset}, {"seed", so.seed}, {"sequences", so.sequences}, {"frames", so.frames_per_sequence}}},
              {"split", "train"},
              {"epochs", c_.cp.epochs},
              {"init", init},
              {"stages", json::array()}};
  // One stage per learning-rate stage, each keyed by the recipe up to it. The latest stage that
  // models/ ships is taken as is, and only the stages after it are planned.
  std::vector<Stage> planned;
  int first = 0;
  for (std::size_t k = 0; k < c_.cp.stages.size(); ++k) {
    recipe["stages"].push_back({{"lr", c_.cp.stages[k].lr}, {"steps", c_.cp.stages[k].steps}});
    Stage s;
    s.kind = "cp";
    s.what = recipe;
    if (o_.retrain) s.what["retrain"] = true;
    s.key = digest(s.what);
    s.name = fmt::format("CP teacher, stage {}/{} (lr {:g}, {} steps)", k + 1, c_.cp.stages.size(), c_.cp.stages[k].lr,
                         c_.cp.stages[k].steps);
    if (!o_.retrain) {
      for (const auto& m : manifest_) {
        if (m.value("recipe", json()) != recipe) continue;
        const fs::path f = models_dir_ / m.at("file").get<std::string>();
        if (fs::exists(f) && adapt::file_digest(f) == m.value("fnv1a64", "")) {
          s.shipped = f;
        } else {
          log().warn("shipped model {} is missing or does not match its checksum: training it", f.string());
        }
      }
    }
    if (!s.shipped.empty()) first = static_cast<int>(k);
    if (s.shipped.empty()) log().debug("no shipped model for recipe {}", recipe.dump());
    planned.push_back(std::move(s));
  }
  if (planned[first].shipped.empty()) first = 0;
  int previous = -1;
  for (std::size_t k = first; k < planned.size(); ++k) {
    Stage s = std::move(planned[k]);
    if (s.shipped.empty()) {
      const CpStage st = c_.cp.stages[k];
      s.estimate_s = st.steps * stage_rate(c_.profile, 0.05, 1.2, 20);
      s.partial = "cp.pt";
      // Its input: the previous stage's model, or the source detector for the first.
      const int init_stage = previous >= 0 ? previous : source_stage(c_.cp.init_setup);
      if (cp_data_ < 0) cp_data_ = data_stage(c_.cp.data);
      const int data = cp_data_;
      s.deps = {init_stage, data};  // named by recipe in its options, not by key
      s.run = [this, st, init_stage, data](const fs::path& dir) -> std::vector<std::string> {
        const fs::path out = dir / "cp.pt";
        nn::DetectorConfig config = profile_;
        config.train.lr = st.lr;
        config.pillar.threads = o_.threads;
        nn::CpTrainOptions cpo;
        nn::CooperativeModel model{nullptr};
        const bool resume = fs::exists(out);
        if (!resume) {
          const fs::path init = artefact(init_stage, stages_[init_stage].kind == "cp" ? "cp.pt" : "model.pt");
          model = nn::initial_cp_model(init.string(), config, cpo.fusion);
        }
        nn::TrainRunOptions run;
        run.epochs = c_.cp.epochs;
        run.out = out;
        run.resume = resume;
        run.device = o_.device;
        run.max_steps = st.steps;
        run.max_seconds = remaining_s();
        run.show_progress = o_.show_progress;
        run.stop = o_.stop;
        const nn::TrainResult r = nn::train_cp(dataset(data), "train", config, cpo, run, model);
        stopped_if(r.stop);
        return {"cp.pt"};
      };
    }
    previous = add(std::move(s));
  }
  cp_stage_ = previous;
  return cp_stage_;
}

json variant_json(const Variant& v) {
  json j{{"sharing", v.sharing}, {"budget_ms", v.budget_ms}, {"tau", v.tau}, {"eps", v.eps},
         {"curriculum", v.curriculum}};
  j["fov"] = v.fov ? json(*v.fov) : json(nullptr);
  if (v.lr) j["lr"] = *v.lr;
  return j;
}

adapt::LabelOptions label_options(const Run& r) {
  adapt::LabelOptions lo;
  lo.sharing = r.variant.sharing;
  lo.budget_ms = r.variant.budget_ms;
  lo.score_threshold = r.variant.tau;
  lo.fov_filter = r.variant.fov;
  lo.filter.fov.eps.eps_max = r.variant.eps[0];
  lo.filter.fov.eps.eps_min = r.variant.eps[1];
  lo.share_seed = r.seed;  // the random policy's draw differs per seed
  return lo;
}

int Runner::labels_stage(const Run& r) {
  const Method m = r.method;
  const int data = data_of_domain_.at(r.domain);
  Stage s;
  s.kind = "labels";
  s.what = {{"method", std::string(adapt::to_string(m))}, {"data", stages_[data].key}, {"limit", c_.adapt.limit}};
  const bool needs_learner = m == Method::st || m == Method::dota;
  if (needs_learner) s.what["model"] = stages_[source_stage(r.setup)].key;
  int cp = -1;
  if (adapt::needs_cp_model(m)) {
    cp = cp_stage();
    s.what["cp"] = stages_[cp].key;
    const adapt::LabelOptions lo = label_options(r);
    s.what["sharing"] = adapt::effective_sharing(m, lo);
    s.what["budget_ms"] = r.variant.budget_ms;
    s.what["tau"] = r.variant.tau;
    const bool fov = adapt::effective_fov_filter(m, lo);
    s.what["fov"] = fov;
    if (fov) s.what["eps"] = r.variant.eps;
    if (s.what["sharing"] == "random") s.what["share_seed"] = r.seed;
  }
  s.key = digest(s.what);
  std::string detail;
  if (adapt::needs_cp_model(m)) {
    detail = fmt::format(" (T {:g} ms, τ {:g}", r.variant.budget_ms, r.variant.tau);
    if (!r.variant.sharing.empty()) detail += ", " + r.variant.sharing;
    if (r.variant.fov && !*r.variant.fov) detail += ", no FoV filter";
    if (r.variant.eps != Variant{}.eps) detail += fmt::format(", ε {:g}/{:g}", r.variant.eps[0], r.variant.eps[1]);
    detail += ")";
  } else if (needs_learner) {
    detail = " from " + r.setup;
  }
  s.name = fmt::format("labels {} on {}{}", adapt::to_string(m), r.domain, detail);
  const double frames = train_frames(data);
  s.estimate_s = frames * (adapt::needs_cp_model(m) ? stage_rate(c_.profile, 0.05, 0.35, 4) : 0.05);
  const int model = needs_learner ? source_stage(r.setup) : -1;
  const Run run = r;
  s.run = [this, run, data, model, cp](const fs::path& dir) -> std::vector<std::string> {
    const core::Dataset& ds = dataset(data);
    adapt::LabelInputs in;
    in.dataset = &ds;
    in.data_name = "data:" + stages_[data].key;
    in.split = "train";
    in.limit = c_.adapt.limit;
    if (model >= 0) in.model = artefact(model, "model.pt");
    if (cp >= 0) in.cp_model = artefact(cp, "cp.pt");
    in.device = o_.device;
    in.show_progress = o_.show_progress;
    const adapt::LabelCache cache(store_.root() / "detections-cache");
    adapt::LabelSet labels = adapt::make_labels(run.method, in, label_options(run), &cache);
    auto idx = ds.split("train");
    if (c_.adapt.limit > 0 && idx.size() > c_.adapt.limit) idx.resize(c_.adapt.limit);
    labels.provenance["quality"] = adapt::label_quality_json(labels, ds, idx);
    adapt::write_label_set(labels, dir / "labels.json");
    return {"labels.json"};
  };
  return add(std::move(s));
}

int Runner::run_index(Run r) {
  const Method m = r.method;
  if (!adapt::fine_tunes(m)) r.seed = c_.seeds.front();  // deterministic methods: one run
  if (adapt::uses_target_labels(m)) r.labels = labels_stage(r);
  const int model = source_stage(r.setup);
  const int data = data_of_domain_.at(r.domain);
  Stage a;
  a.kind = "adapt";
  a.what = {{"method", std::string(adapt::to_string(m))}, {"model", stages_[model].key}, {"data", stages_[data].key},
            {"epochs", c_.adapt.epochs}, {"lr", r.variant.lr.value_or(c_.adapt.lr)}, {"limit", c_.adapt.limit},
            {"val_limit", c_.adapt.val_limit}};
  if (c_.adapt.batch_size) a.what["batch_size"] = *c_.adapt.batch_size;
  if (adapt::fine_tunes(m)) a.what["seed"] = r.seed;
  if (r.labels >= 0) a.what["labels"] = stages_[r.labels].key;
  if (m == Method::lde || m == Method::lde_full) a.what["curriculum"] = r.variant.curriculum;
  int source_data = -1;
  if (m == Method::sn) {
    if (source_data_ < 0) source_data_ = data_stage(c_.source.data);
    source_data = source_data_;
    a.what["source_data"] = stages_[source_data].key;
  }
  a.key = digest(a.what);
  a.name = fmt::format("adapt {} {} {}{}{}{}", r.domain, r.setup, adapt::to_string(m),
                       adapt::fine_tunes(m) ? fmt::format(" seed {}", r.seed) : "",
                       r.variant.lr ? fmt::format(" lr {:g}", *r.variant.lr) : "",
                       r.labels >= 0 && adapt::needs_cp_model(m) ? " [" + stages_[r.labels].name.substr(7) + "]" : "");
  a.partial = adapt::fine_tunes(m) ? "model.pt" : "";
  const double frames = train_frames(source_data >= 0 ? source_data : data);  // SN fine-tunes on source frames
  const double batch = c_.adapt.batch_size.value_or(profile_.train.batch_size);
  a.estimate_s = adapt::fine_tunes(m) ? c_.adapt.epochs * (frames / batch * stage_rate(c_.profile, 0.03, 0.15, 3.6) +
                                                           (c_.adapt.val_limit ? c_.adapt.val_limit : 12) * 0.05)
                                      : frames * 0.05;
  const int labels = r.labels;
  const Run run = r;
  a.run = [this, run, model, data, labels, source_data](const fs::path& dir) -> std::vector<std::string> {
    const core::Dataset& ds = dataset(data);
    std::optional<adapt::LabelSet> set;
    if (labels >= 0) set = adapt::read_label_set(artefact(labels, "labels.json"));
    adapt::AdaptInputs in;
    in.target = &ds;
    in.target_name = run.domain;
    in.model = artefact(model, "model.pt");
    in.out = dir / "model.pt";
    in.labels = set ? &*set : nullptr;
    if (source_data >= 0) {
      in.source = &dataset(source_data);
      in.source_name = "source";
    }
    adapt::AdaptOptions ao;
    ao.epochs = c_.adapt.epochs;
    ao.lr = run.variant.lr.value_or(c_.adapt.lr);
    ao.curriculum = run.variant.curriculum;
    ao.limit = c_.adapt.limit;
    ao.val_limit = c_.adapt.val_limit;
    ao.seed = run.seed;
    ao.batch_size = c_.adapt.batch_size;
    ao.resume = adapt::fine_tunes(run.method) && fs::exists(in.out);
    ao.device = o_.device;
    ao.show_progress = o_.show_progress;
    ao.stop = o_.stop;
    ao.max_seconds = remaining_s();
    const adapt::AdaptResult res = adapt::adapt_detector(run.method, in, ao);
    if (res.interrupted) throw Stopped{o_.stop && o_.stop->load() ? "interrupted" : "time box"};
    return {"model.pt", "model.json"};
  };
  r.adapt = add(std::move(a));

  Stage e;
  e.kind = "eval";
  e.what = {{"adapt", stages_[r.adapt].key}, {"split", "test"}, {"limit", c_.adapt.test_limit}};
  e.key = digest(e.what);
  e.name = "test " + stages_[r.adapt].name.substr(6);
  e.estimate_s = (c_.adapt.test_limit ? c_.adapt.test_limit : 100) * 0.05;
  const int adapt_stage = r.adapt;
  e.run = [this, adapt_stage, data](const fs::path& dir) -> std::vector<std::string> {
    const core::Dataset& ds = dataset(data);
    auto idx = ds.split("test");
    if (c_.adapt.test_limit > 0 && idx.size() > c_.adapt.test_limit) idx.resize(c_.adapt.test_limit);
    nn::Detector det = nn::Detector::load(artefact(adapt_stage, "model.pt"), o_.device);
    io::write_detections(nn::detect_frames(det, ds, idx, o_.show_progress), dir / "detections.json");
    return {"detections.json"};
  };
  r.eval = add(std::move(e));
  if (auto it = run_of_eval_.find(r.eval); it != run_of_eval_.end()) return it->second;
  runs_.push_back(r);
  return run_of_eval_[r.eval] = static_cast<int>(runs_.size()) - 1;
}

void Runner::plan() {
  for (const auto& [name, d] : c_.domains) data_of_domain_[name] = data_stage(d);
  Variant base;
  base.budget_ms = c_.labels.budget_ms;
  base.tau = c_.labels.tau;
  auto make = [&](const std::string& d, const std::string& s, Method m, std::uint64_t seed, const Variant& v) {
    Run r;
    r.domain = d;
    r.setup = s;
    r.method = m;
    r.seed = seed;
    r.variant = v;
    return run_index(r);
  };
  // Table I: every method × domain × setup × seed, in the order a partial run is most useful in:
  // seed by seed, the focus setup first (Tables III–V use it too), the central methods first.
  std::vector<std::string> setups{c_.tables.focus_setup};
  for (const auto& s : c_.setups)
    if (s != c_.tables.focus_setup) setups.push_back(s);
  // Within a setup the paper's central comparison first: pretrained, lde, upper-bound,
  // cp4adaptation, then the other rows in table order.
  std::vector<Method> order;
  for (Method m : {Method::pretrained, Method::lde, Method::upper_bound, Method::cp4adaptation}) {
    if (std::find(c_.methods.begin(), c_.methods.end(), m) != c_.methods.end()) order.push_back(m);
  }
  for (Method m : c_.methods)
    if (std::find(order.begin(), order.end(), m) == order.end()) order.push_back(m);
  const std::string fd = c_.tables.focus_domain, fs_ = c_.tables.focus_setup;
  const bool has_lde = std::find(c_.methods.begin(), c_.methods.end(), Method::lde) != c_.methods.end();
  // Seed by seed, every table: a run stopped after its first seed has all five tables with one
  // seed rather than Table I with three and nothing else.
  for (auto seed : c_.seeds) {
    for (const auto& [d, data] : c_.domains) {
      for (const auto& s : setups) {
        for (Method m : order) {
          const int i = make(d, s, m, seed, base);
          auto& cell = table1_[{d, s, m}];
          if (std::find(cell.begin(), cell.end(), i) == cell.end()) cell.push_back(i);
        }
      }
    }
    if (!has_lde) continue;
    // Table III: LDE with one component off at a time (paper Table III), and the full method.
    if (c_.tables.ablation) {
      Variant no_ccl = base, no_fov = base, random = base;
      no_ccl.curriculum = false;
      no_fov.fov = false;
      random.sharing = "random";
      ablation_["1,1,0"].push_back(make(fd, fs_, Method::lde, seed, no_ccl));
      ablation_["1,0,1"].push_back(make(fd, fs_, Method::lde, seed, no_fov));
      ablation_["0,1,1"].push_back(make(fd, fs_, Method::lde, seed, random));
      ablation_["1,1,1"].push_back(make(fd, fs_, Method::lde, seed, base));
    }
    // Table IV: the budget T, every domain.
    for (const auto& [d, data] : c_.domains) {
      for (double t : c_.tables.budgets_ms) {
        Variant v = base;
        v.budget_ms = t;
        budget_[{d, t}].push_back(make(d, fs_, Method::lde, seed, v));
      }
    }
    // Learning-rate sensitivity on the focus domain and setup.
    for (double lr : c_.tables.lrs) {
      for (Method m : kLrTableMethods) {
        if (std::find(c_.methods.begin(), c_.methods.end(), m) == c_.methods.end()) continue;
        Variant v = base;
        if (lr != c_.adapt.lr) v.lr = lr;  // the config's own rate is Table I's run
        lr_[{m, lr}].push_back(make(fd, fs_, m, seed, v));
      }
    }
    // Table V: τ × (ε_max, ε_min) on the focus domain.
    for (double tau : c_.tables.taus) {
      for (const auto& eps : c_.tables.eps) {
        Variant v = base;
        v.tau = tau;
        v.eps = eps;
        tau_eps_[{tau, eps[0], eps[1]}].push_back(make(fd, fs_, Method::lde, seed, v));
      }
    }
  }
}

const core::Dataset& Runner::dataset(int stage) {
  auto it = datasets_.find(stage);
  if (it == datasets_.end()) {
    it = datasets_.emplace(stage, data::open_dataset((store_.dir("data", stages_[stage].key) / "data").string())).first;
  }
  return *it->second;
}

std::string format_duration_s(double s) {
  if (s < 90) return fmt::format("{:.0f} s", s);
  if (s < 5400) return fmt::format("{:.0f} min", s / 60);
  return fmt::format("{:.1f} h", s / 3600);
}

}  // namespace

std::string format_plan(const std::vector<PlannedStage>& plan) {
  std::string s;
  std::map<std::string, int> count;
  double todo = 0;
  for (const auto& p : plan) {
    s += fmt::format("  {:<8} {:<7} {}\n", p.state, p.kind, p.name);
    ++count[p.state];
    if (p.state == "to run" || p.state == "partial") todo += p.estimate_s;
  }
  s += fmt::format("{} stages: {} cached, {} shipped, {} partial, {} to run; estimated {} on this machine's profile rates\n",
                   plan.size(), count["cached"], count["shipped"], count["partial"], count["to run"], format_duration_s(todo));
  return s;
}

namespace {

std::vector<PlannedStage> Runner::planned() {
  std::vector<PlannedStage> plan;
  for (const auto& s : stages_) plan.push_back({s.kind, s.key, s.name, state_of(s), s.estimate_s});
  return plan;
}

void Runner::run_stage(Stage& s) {
  const fs::path dir = store_.dir(s.kind, s.key);
  fs::create_directories(dir);
  const auto t = std::chrono::steady_clock::now();
  const std::vector<std::string> files = s.run(dir);
  json what = s.what;
  what["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
  store_.finish(s.kind, s.key, files, what);
}

RunSummary Runner::execute_one(const std::string& id) {
  RunSummary summary;
  const auto it = by_id_.find(id);
  if (it == by_id_.end()) throw UsageError(fmt::format("--only-stage {}: no such stage in the plan of {}", id, c_.file.string()));
  Stage& s = stages_[it->second];
  summary.plan.push_back({s.kind, s.key, s.name, state_of(s), s.estimate_s});
  if (summary.plan.back().state == "cached" || summary.plan.back().state == "shipped") {
    log().info("stage {} {} is complete already", s.kind, s.name);
    summary.complete = true;
    return summary;
  }
  for (int d : s.deps) {
    const Stage& in = stages_[d];
    if (in.shipped.empty() && !store_.complete(in.kind, in.key))
      throw UsageError(fmt::format("--only-stage {}: its input {}/{} ({}) is not complete", id, in.kind, in.key, in.name));
  }
  log().info("stage {} {} (estimate {})", s.kind, s.name, format_duration_s(s.estimate_s));
  try {
    run_stage(s);
    summary.ran = 1;
    summary.complete = true;
  } catch (const Stopped& st) {
    summary.stopped = st.why;
  }
  summary.seconds = elapsed();
  return summary;
}

/// Starts `argv` as a child process with stdout and stderr into `log` (truncated); its pid. The
/// child is killed when this process dies (kill -9 included), so a rerun never finds a worker of
/// the previous run still writing a stage.
pid_t spawn_worker(const std::vector<std::string>& argv, const fs::path& log) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw IoError(log.string(), std::strerror(errno));
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid == 0) {  // only async-signal-safe calls until exec
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(127);
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  ::close(fd);
  if (pid < 0) throw IoError(argv[0], std::string("cannot start a worker: ") + std::strerror(errno));
  return pid;
}

std::vector<std::string> Runner::worker_command(int threads) const {
  const fs::path lde = o_.slurm.lde.empty() ? fs::read_symlink("/proc/self/exe") : o_.slurm.lde;
  std::vector<std::string> argv = {lde.string(), "experiment", "--config", fs::absolute(c_.file).string(), "--out",
                                   fs::absolute(o_.out).string(), "--threads", std::to_string(threads)};
  if (!o_.models_dir.empty()) argv.insert(argv.end(), {"--models", fs::absolute(o_.models_dir).string()});
  if (o_.retrain) argv.push_back("--retrain");
  if (!o_.slurm.device.empty()) argv.insert(argv.end(), {"--device", o_.slurm.device});
  return argv;
}

RunSummary Runner::execute_parallel() {
  RunSummary summary;
  summary.plan = planned();
  std::printf("lde experiment %s: plan (%d worker processes)\n%s", c_.name.c_str(), o_.jobs,
              format_plan(summary.plan).c_str());
  std::fflush(stdout);
  if (o_.dry_run) return summary;
  fs::create_directories(store_.root());
  const fs::path logs = fs::absolute(o_.out) / "logs";
  fs::create_directories(logs);
  const int threads = std::max(1, o_.threads / o_.jobs);
  std::vector<int> todo;
  std::vector<bool> done(stages_.size(), false);
  for (std::size_t i = 0; i < stages_.size(); ++i) {
    const std::string& st = summary.plan[i].state;
    if (st == "cached" || st == "shipped") done[i] = true;
    else todo.push_back(static_cast<int>(i));
  }
  const int total = static_cast<int>(todo.size());
  // Longest estimated chain from each stage to the end (stages come after their inputs): among
  // the ready stages the one heading the longest chain starts first, so the run does not end on
  // one long chain started late.
  std::vector<double> chain(stages_.size(), 0);
  for (std::size_t i = stages_.size(); i-- > 0;) {
    chain[i] += done[i] ? 0 : stages_[i].estimate_s;
    for (int d : stages_[i].deps) chain[d] = std::max(chain[d], chain[i]);
  }
  std::map<pid_t, std::pair<int, std::chrono::steady_clock::time_point>> running;
  std::string failure;
  int started = 0;
  while (!todo.empty() || !running.empty()) {
    const bool stop = (o_.stop && o_.stop->load()) || (o_.max_seconds > 0 && elapsed() >= o_.max_seconds);
    if (stop && summary.stopped.empty()) summary.stopped = o_.stop && o_.stop->load() ? "interrupted" : "time box";
    while (failure.empty() && summary.stopped.empty() && static_cast<int>(running.size()) < o_.jobs) {
      auto is_ready = [&](int i) {
        return std::all_of(stages_[i].deps.begin(), stages_[i].deps.end(), [&](int d) { return done[d]; });
      };
      auto ready = todo.end();
      for (auto t = todo.begin(); t != todo.end(); ++t)
        if (is_ready(*t) && (ready == todo.end() || chain[*t] > chain[*ready])) ready = t;
      if (ready == todo.end()) break;
      const int i = *ready;
      todo.erase(ready);
      const Stage& s = stages_[i];
      // A stage that will run alone (nothing else running or ready) gets every thread.
      const bool alone = running.empty() && std::none_of(todo.begin(), todo.end(), is_ready);
      std::vector<std::string> argv = worker_command(alone ? o_.threads : threads);
      argv.insert(argv.end(), {"--only-stage", s.kind + "/" + s.key});
      if (o_.max_seconds > 0) argv.insert(argv.end(), {"--max-minutes", fmt::format("{}", (o_.max_seconds - elapsed()) / 60)});
      const fs::path log_file = logs / (s.kind + "-" + s.key + ".log");
      const pid_t pid = spawn_worker(argv, log_file);
      running[pid] = {i, std::chrono::steady_clock::now()};
      log().info("stage {}/{} started: {} {} (estimate {}; log {})", ++started, total, s.kind, s.name,
                 format_duration_s(s.estimate_s), log_file.string());
    }
    if (running.empty()) break;  // nothing runnable: stopped, failed, or (never) a cycle
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, 0);
    if (pid < 0) {
      if (errno == EINTR) continue;  // Ctrl-C: the workers got it too and stop at a checkpoint
      throw IoError("waitpid", std::strerror(errno));
    }
    const auto it = running.find(pid);
    if (it == running.end()) continue;
    const auto [i, t0] = it->second;
    running.erase(it);
    const Stage& s = stages_[i];
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (WIFEXITED(status) && WEXITSTATUS(status) == 0 && store_.complete(s.kind, s.key)) {
      done[i] = true;
      ++summary.ran;
      log().info("stage finished: {} {} in {} ({} running, {} to start)", s.kind, s.name, format_duration_s(secs),
                 running.size(), todo.size());
    } else if (WIFEXITED(status) && (WEXITSTATUS(status) == 75 || WEXITSTATUS(status) == 130)) {
      if (summary.stopped.empty()) summary.stopped = WEXITSTATUS(status) == 130 ? "interrupted" : "time box";
    } else if (failure.empty()) {
      failure = fmt::format("stage {} {} failed ({}); its output: {}", s.kind, s.name,
                            WIFEXITED(status) ? fmt::format("exit {}", WEXITSTATUS(status))
                                              : fmt::format("signal {}", WTERMSIG(status)),
                            (logs / (s.kind + "-" + s.key + ".log")).string());
    }
  }
  if (!failure.empty()) throw Error(failure);
  summary.seconds = elapsed();
  write_outputs(summary.stopped.empty(), summary);
  return summary;
}

RunSummary Runner::submit_slurm() {
  RunSummary summary;
  summary.plan = planned();
  std::printf("lde experiment %s: plan\n%s", c_.name.c_str(), format_plan(summary.plan).c_str());
  std::fflush(stdout);
  if (o_.dry_run) return summary;
  const fs::path out = fs::absolute(o_.out);
  const fs::path jobs_dir = out / "slurm";
  fs::create_directories(jobs_dir);
  fs::create_directories(store_.root());
  const std::vector<std::string> common = worker_command(o_.threads);

  std::map<int, std::string> job_of;
  json jobs = json::object();
  for (std::size_t i = 0; i < stages_.size(); ++i) {
    const Stage& s = stages_[i];
    const std::string& state = summary.plan[i].state;
    if (state == "cached" || state == "shipped") continue;
    slurm::Job job;
    const std::string id = s.kind + "/" + s.key;
    job.name = "lde-" + s.kind + "-" + s.key.substr(0, 8);
    job.script = jobs_dir / (s.kind + "-" + s.key + ".sh");
    job.log = jobs_dir / (s.kind + "-" + s.key + ".log");
    for (int d : s.deps)
      if (auto j = job_of.find(d); j != job_of.end()) job.after.push_back(j->second);
    std::vector<std::string> argv = common;
    argv.insert(argv.end(), {"--only-stage", id});
    slurm::write_script(job.script, fmt::format("lde experiment {}: stage {} ({})", c_.name, s.name, id), argv);
    job_of[static_cast<int>(i)] = slurm::submit(o_.slurm.sbatch, o_.slurm.args, job);
    jobs[id] = {{"job", job_of[static_cast<int>(i)]}, {"name", s.name}, {"after", job.after}};
    summary.jobs.emplace_back(id, job_of[static_cast<int>(i)]);
    log().info("submitted {} {} as job {}{}", s.kind, s.name, job_of[static_cast<int>(i)],
               job.after.empty() ? "" : " (after " + fmt::format("{}", fmt::join(job.after, ", ")) + ")");
  }
  // The tables, results.json and report: this same command, every stage then cached.
  slurm::Job report;
  report.name = "lde-report-" + c_.name;
  report.script = jobs_dir / "report.sh";
  report.log = jobs_dir / "report.log";
  for (const auto& [i, id] : job_of) report.after.push_back(id);
  slurm::write_script(report.script, fmt::format("lde experiment {}: the tables and report", c_.name), common);
  const std::string rid = slurm::submit(o_.slurm.sbatch, o_.slurm.args, report);
  jobs["report"] = {{"job", rid}, {"after", report.after}};
  summary.jobs.emplace_back("report", rid);
  io::write_file_atomic(jobs_dir / "jobs.json", jobs.dump(2) + "\n");
  summary.seconds = elapsed();
  return summary;
}

RunSummary Runner::execute() {
  if (!o_.only_stage.empty()) return execute_one(o_.only_stage);
  if (o_.executor == RunOptions::Executor::slurm) return submit_slurm();
  if (o_.jobs > 1) return execute_parallel();
  RunSummary summary;
  summary.plan = planned();
  std::printf("lde experiment %s: plan\n%s", c_.name.c_str(), format_plan(summary.plan).c_str());
  std::fflush(stdout);
  if (o_.dry_run) return summary;

  fs::create_directories(store_.root());
  double todo = 0;
  for (const auto& p : summary.plan) {
    if (p.state == "to run" || p.state == "partial") todo += p.estimate_s;
  }
  double done_est = 0;
  const auto t_run = std::chrono::steady_clock::now();
  int k = 0, total = 0;
  for (const auto& p : summary.plan) total += p.state == "to run" || p.state == "partial";
  try {
    for (std::size_t i = 0; i < stages_.size(); ++i) {
      Stage& s = stages_[i];
      if (!s.shipped.empty() || store_.complete(s.kind, s.key)) continue;
      check_stop();
      if (o_.max_seconds > 0) remaining_s();
      ++k;
      const double spent = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_run).count();
      const double eta = done_est > 0 ? spent / done_est * (todo - done_est) : todo - done_est;
      log().info("stage {}/{}: {} {} (estimate {}; experiment ETA {})", k, total, s.kind, s.name,
                 format_duration_s(s.estimate_s), format_duration_s(std::max(0.0, eta)));
      run_stage(s);
      done_est += s.estimate_s;
      ++summary.ran;
    }
  } catch (const Stopped& st) {
    summary.stopped = st.why;
  }
  summary.seconds = elapsed();
  write_outputs(summary.stopped.empty(), summary);
  return summary;
}

RunResult Runner::result_of(int run) {
  RunResult res;
  const Run& r = runs_[run];
  const Stage& ev = stages_[r.eval];
  const Stage& ad = stages_[r.adapt];
  if (r.labels >= 0 && store_.complete("labels", stages_[r.labels].key)) {
    const json lab = read_json(store_.dir("labels", stages_[r.labels].key) / "labels.json");
    const json& prov = lab.at("provenance");
    res.labels = {{"quality", prov.value("quality", json())}};
    if (prov.contains("packet_bytes_per_frame")) res.labels["packet_bytes_per_frame"] = prov["packet_bytes_per_frame"];
    if (prov.contains("filter_counts")) res.labels["filter_counts"] = prov["filter_counts"];
    std::size_t n = 0;
    for (const auto& f : lab.at("frames")) n += f.at("boxes").size();
    res.labels["labels_per_frame"] = lab.at("frames").empty() ? 0.0 : static_cast<double>(n) / lab.at("frames").size();
  }
  if (store_.complete("adapt", ad.key)) {
    const fs::path rec = store_.dir("adapt", ad.key) / "model.json";
    if (fs::exists(rec)) {
      for (const auto& e : read_json(rec).value("history", json::array())) {
        if (e.contains("val") && !e["val"].is_null()) {
          res.curve.push_back({{"epoch", e["epoch"]}, {"ap30", e["val"].value("ap30", 0.0)}, {"ap50", e["val"].value("ap50", 0.0)}});
          res.val50 = e["val"].value("ap50", 0.0);
        }
      }
    }
  }
  if (!store_.complete("eval", ev.key)) return res;
  const core::Dataset& ds = dataset(data_of_domain_.at(r.domain));
  const io::DetectionSet det = io::read_detections(store_.dir("eval", ev.key) / "detections.json");
  auto idx = ds.split("test");
  if (c_.adapt.test_limit > 0 && idx.size() > c_.adapt.test_limit) idx.resize(c_.adapt.test_limit);
  eval::GroundTruthOptions gt;
  gt.range = ds.info().bev_range;
  std::vector<eval::EvalFrame> frames;
  std::vector<std::string> clusters;
  for (std::size_t i : idx) {
    const core::Frame f = ds.frame(i);
    clusters.push_back(f.sequence);
    eval::EvalFrame e;
    e.gt = eval::learner_ground_truth(f, gt);
    if (const auto* fd = det.find(f.sequence, f.index)) {
      for (const auto& b : fd->boxes) {
        e.detections.push_back(b.box);
        e.scores.push_back(b.score.value_or(1.0));
      }
    }
    frames.push_back(std::move(e));
  }
  eval::EvalOptions eo;
  eo.bands.clear();
  const eval::EvalResult er = eval::evaluate(frames, eo);
  res.ap30 = er.overall.find(0.3)->ap.value_or(0);
  res.ap50 = er.overall.find(0.5)->ap.value_or(0);
  res.ap70 = er.overall.find(0.7)->ap.value_or(0);
  for (const auto& f : frames) res.matched.push_back(eval::match_frame(f, {0.3, 0.5}));
  clusters_[r.domain] = std::move(clusters);
  res.done = true;
  return res;
}

// Mean ± std over the finished runs of a cell, in percent; "…" when none has finished.
struct CellValue {
  std::vector<double> v;
  std::size_t expected = 0;
  std::optional<double> mean() const {
    if (v.empty()) return std::nullopt;
    return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  }
  std::string text(std::optional<double> below_of = std::nullopt) const {
    const auto m = mean();
    if (!m) return "…";
    std::string s = pct(*m);
    if (v.size() > 1) {
      double ss = 0;
      for (double x : v) ss += (x - *m) * (x - *m);
      s += " ± " + pct(std::sqrt(ss / static_cast<double>(v.size() - 1)));
    }
    if (below_of && *m < *below_of - 1e-12) s += " ↓";
    if (v.size() < expected) s += fmt::format(" ({}/{})", v.size(), expected);
    return s;
  }
};

CellValue cell(const std::vector<int>& runs, std::map<int, RunResult>& results, double RunResult::*field) {
  CellValue c;
  c.expected = runs.size();
  for (int r : runs) {
    if (results.at(r).done) c.v.push_back(results.at(r).*field);
  }
  return c;
}

// Bold the best, underline the second of `rows` (indices) in column `col` by value.
void mark_best(Table& t, const std::vector<std::pair<std::size_t, std::optional<double>>>& values, std::size_t col) {
  std::vector<std::pair<double, std::size_t>> v;
  for (const auto& [row, x] : values)
    if (x) v.push_back({*x, row});
  std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  // Only distinct values are marked: a tie for first marks nothing.
  const auto value = [&](std::size_t k) { return k < v.size() ? v[k].first : -1.0; };
  if (v.size() >= 2 && value(0) > value(1) + 1e-12) {
    t.rows[v[0].second][col] = "**" + t.rows[v[0].second][col] + "**";
    if (value(1) > value(2) + 1e-12) t.rows[v[1].second][col] = "_" + t.rows[v[1].second][col] + "_";
  }
}

std::vector<Table> Runner::tables(std::map<int, RunResult>& res, json& intervals) {
  std::vector<Table> out;
  const std::string fd = c_.tables.focus_domain, fs_ = c_.tables.focus_setup;
  const std::string seeds = c_.seeds.size() > 1 ? fmt::format("mean ± std over {} seeds", c_.seeds.size()) : "one seed";
  auto pretrained_of = [&](const std::string& d, const std::string& s, double RunResult::*f) -> std::optional<double> {
    auto it = table1_.find({d, s, Method::pretrained});
    if (it == table1_.end()) return std::nullopt;
    return cell(it->second, res, f).mean();
  };

  // Tables I and I-b: a "Method" column, then two columns per domain · setup.
  const auto domain_setup_columns = [&](Table& t, const char* a, const char* b) {
    t.columns = {"Method"};
    for (const auto& [d, data] : c_.domains) {
      for (const auto& s : c_.setups) {
        t.groups.push_back({d + " · " + s, 2});
        t.columns.push_back(a);
        t.columns.push_back(b);
      }
    }
  };
  // Table I
  {
    Table t;
    t.id = "I";
    t.title = "test AP after adaptation, per target domain and pretrained setup";
    domain_setup_columns(t, "AP@0.3", "AP@0.5");
    std::vector<std::vector<std::pair<std::size_t, std::optional<double>>>> ranks(t.columns.size());
    for (Method m : c_.methods) {
      std::vector<std::string> row{std::string(adapt::to_string(m))};
      for (const auto& [d, data] : c_.domains) {
        for (const auto& s : c_.setups) {
          for (double RunResult::*f : {&RunResult::ap30, &RunResult::ap50}) {
            const CellValue v = cell(table1_.at({d, s, m}), res, f);
            row.push_back(v.text(m == Method::pretrained ? std::nullopt : pretrained_of(d, s, f)));
            if (m != Method::pretrained && m != Method::upper_bound) ranks[row.size() - 1].push_back({t.rows.size(), v.mean()});
          }
        }
      }
      if (m == Method::pretrained) t.rules_after.push_back(t.rows.size());
      t.rows.push_back(row);
    }
    for (std::size_t c = 1; c < ranks.size(); ++c) mark_best(t, ranks[c], c);
    t.note = fmt::format("AP in % on the test split (learner's own ground truth, global sort, DESIGN §11), {}, "
                         "after {} epochs at lr {:g}. ↓: below pretrained. Best in bold, second underlined "
                         "(upper bound excluded).", seeds, c_.adapt.epochs, c_.adapt.lr);
    out.push_back(std::move(t));
  }
  // Table I, intervals: each method's AP@0.5 difference to pretrained and to lde.
  if (c_.bootstrap.replicates > 0) {
    Table t;
    t.id = "I-b";
    t.title = "AP@0.5 differences with paired sequence-bootstrap 95% intervals";
    domain_setup_columns(t, "vs pretrained", "vs lde");
    auto matched = [&](const std::vector<int>& runs) {
      std::vector<std::vector<eval::MatchedFrame>> m;
      for (int r : runs)
        if (res.at(r).done) m.push_back(res.at(r).matched);
      return m;
    };
    eval::BootstrapOptions bo;
    bo.replicates = c_.bootstrap.replicates;
    bo.seed = c_.bootstrap.seed;
    for (Method m : c_.methods) {
      if (m == Method::pretrained) continue;
      std::vector<std::string> row{std::string(adapt::to_string(m))};
      for (const auto& [d, data] : c_.domains) {
        for (const auto& s : c_.setups) {
          for (Method ref : {Method::pretrained, Method::lde}) {
            auto it = table1_.find({d, s, ref});
            if (ref == m || it == table1_.end()) {
              row.push_back("");
              continue;
            }
            const auto a = matched(table1_.at({d, s, m})), b = matched(it->second);
            if (a.empty() || b.empty()) {
              row.push_back("…");
              continue;
            }
            const auto ci = eval::paired_bootstrap(a, b, clusters_.at(d), 1, bo);
            row.push_back(fmt::format("{:+.1f} [{:+.1f}, {:+.1f}]", 100 * ci.difference, 100 * ci.low, 100 * ci.high));
            intervals.push_back({{"domain", d}, {"setup", s}, {"method", std::string(adapt::to_string(m))},
                                 {"reference", std::string(adapt::to_string(ref))}, {"metric", "ap50"},
                                 {"difference", ci.difference}, {"low", ci.low}, {"high", ci.high},
                                 {"replicates", ci.replicates}, {"sequences", ci.clusters}});
          }
        }
      }
      t.rows.push_back(row);
    }
    t.note = fmt::format("AP@0.5 points, A − B, each side averaged over its seeds; {} replicates resampling whole test "
                         "sequences with replacement (frames of a sequence are correlated), both methods on the same "
                         "resample. An interval that contains 0 is no evidence of a difference.",
                         c_.bootstrap.replicates);
    out.push_back(std::move(t));
  }
  // Table II: label quality on the adaptation split.
  if (c_.tables.label_quality) {
    Table t;
    t.id = "II";
    t.title = "pseudo-label quality on the adaptation split";
    t.columns = {"Method"};
    for (const auto& [d, data] : c_.domains) {
      t.groups.push_back({d + " · recall", 2});
      t.groups.push_back({d + " · precision", 2});
      for (const char* c : {"IoU@0.3", "IoU@0.5", "IoU@0.3", "IoU@0.5"}) t.columns.push_back(c);
    }
    for (Method m : c_.methods) {
      if (!adapt::uses_target_labels(m) || m == Method::upper_bound) continue;
      std::vector<std::string> row{std::string(adapt::to_string(m))};
      for (const auto& [d, data] : c_.domains) {
        const auto& runs = table1_.at({d, fs_, m});
        const json* q = nullptr;
        for (int r : runs)
          if (!res.at(r).labels.is_null() && !res.at(r).labels["quality"].is_null()) q = &res.at(r).labels["quality"];
        for (const char* k : {"recall30", "recall50", "precision30", "precision50"}) {
          row.push_back(!q ? "…" : q->contains(k) && !(*q)[k].is_null() ? pct((*q)[k].get<double>()) : "n/a");
        }
      }
      t.rows.push_back(row);
    }
    t.note = "Recall and precision (%) of every label a method trains on (ignored ones excluded) against the learner's "
             "own ground truth; st and dota from the " + fs_ + " detector.";
    out.push_back(std::move(t));
  }
  const auto ap_cells = [&](const std::vector<int>& runs, std::vector<std::string>& row, const std::string& d,
                            const std::string& s) {
    for (double RunResult::*f : {&RunResult::ap30, &RunResult::ap50}) {
      row.push_back(cell(runs, res, f).text(pretrained_of(d, s, f)));
    }
  };
  const auto pretrained_row = [&](std::vector<std::string> row, const std::string& d, const std::string& s) {
    auto it = table1_.find({d, s, Method::pretrained});
    for (double RunResult::*f : {&RunResult::ap30, &RunResult::ap50}) {
      row.push_back(it == table1_.end() ? "" : cell(it->second, res, f).text());
    }
    return row;
  };
  // Table III: ablation.
  if (!ablation_.empty()) {
    Table t;
    t.id = "III";
    t.title = "ablation of LDE's components on " + fd + " · " + fs_;
    t.columns = {"Adapt FS", "FoV-Filter", "CCL", "AP@0.3", "AP@0.5"};
    t.rows.push_back(pretrained_row({"pretrained", "", ""}, fd, fs_));
    t.rules_after = {0, 3};
    for (const char* k : {"1,1,0", "1,0,1", "0,1,1", "1,1,1"}) {
      std::vector<std::string> row;
      for (int i = 0; i < 3; ++i) row.push_back(k[2 * i] == '1' ? "✓" : "✗");
      ap_cells(ablation_.at(k), row, fd, fs_);
      t.rows.push_back(row);
    }
    t.note = "Adapt FS ✗: random cells instead of the greedy planner under the same budget; FoV-Filter ✗: every CP "
             "box ≥ τ is a label; CCL ✗: τ_c = τ for every epoch. " + seeds + ".";
    out.push_back(std::move(t));
  }
  // Table IV: the budget.
  if (!budget_.empty()) {
    Table t;
    t.id = "IV";
    t.title = "the communication budget T";
    t.columns = {"Budget"};
    for (const auto& [d, data] : c_.domains) {
      t.groups.push_back({d + " · " + fs_, 3});
      for (const char* c : {"AP@0.3", "AP@0.5", "kB/frame"}) t.columns.push_back(c);
    }
    std::vector<std::string> pre{"pretrained"};
    for (const auto& [d, data] : c_.domains) {
      pre = pretrained_row(pre, d, fs_);
      pre.push_back("0");
    }
    t.rows.push_back(pre);
    t.rules_after = {0};
    for (double b : c_.tables.budgets_ms) {
      std::vector<std::string> row{fmt::format("T = {:g} ms", b)};
      for (const auto& [d, data] : c_.domains) {
        const auto& runs = budget_.at({d, b});
        ap_cells(runs, row, d, fs_);
        std::string kb = "…";
        for (int r : runs) {
          const json& l = res.at(r).labels;
          if (!l.is_null() && l.contains("packet_bytes_per_frame")) kb = fmt::format("{:.0f}", l["packet_bytes_per_frame"].get<double>() / 1000);
        }
        row.push_back(kb);
      }
      t.rows.push_back(row);
    }
    t.note = "LDE at each budget (greedy planner); kB/frame: the feature packets the learner received per frame. "
             "T = 10 and 30 ms are beyond the paper: with this project's feature sizes the budget binds there.";
    out.push_back(std::move(t));
  }
  // Table V: τ × ε.
  if (!tau_eps_.empty()) {
    Table t;
    t.id = "V";
    t.title = "label-filter parameters on " + fd + " · " + fs_;
    t.columns = {"Conf."};
    for (const auto& e : c_.tables.eps) {
      t.groups.push_back({fmt::format("ε_max = {:g}, ε_min = {:g}", e[0], e[1]), 2});
      t.columns.push_back("AP@0.3");
      t.columns.push_back("AP@0.5");
    }
    std::vector<std::string> pre{"pretrained"};
    for (std::size_t k = 0; k < c_.tables.eps.size(); ++k) pre = pretrained_row(pre, fd, fs_);
    t.rows.push_back(pre);
    t.rules_after = {0};
    for (double tau : c_.tables.taus) {
      std::vector<std::string> row{fmt::format("τ = {:g}", tau)};
      for (const auto& e : c_.tables.eps) ap_cells(tau_eps_.at({tau, e[0], e[1]}), row, fd, fs_);
      t.rows.push_back(row);
    }
    t.note = "τ: the CP score threshold of the labels (and the curriculum's last stage); ε: the box shrink of the "
             "FoV filter (eq. 7; 1, 1 = no shrink). The pretrained model does not depend on them.";
    out.push_back(std::move(t));
  }
  // Learning-rate sensitivity: val AP@0.5 of the last epoch (the test split chooses nothing).
  if (!lr_.empty()) {
    Table t;
    t.id = "L";
    t.title = "learning-rate sensitivity on " + fd + " · " + fs_ + " (val AP@0.5, last epoch)";
    t.columns = {"Method"};
    for (double lr : c_.tables.lrs) t.columns.push_back(fmt::format("lr {:g}", lr));
    for (Method m : kLrTableMethods) {
      if (std::find(c_.methods.begin(), c_.methods.end(), m) == c_.methods.end()) continue;
      std::vector<std::string> row{std::string(adapt::to_string(m))};
      for (double lr : c_.tables.lrs) {
        CellValue v;
        const auto& runs = lr_.at({m, lr});
        v.expected = runs.size();
        for (int r : runs)
          if (res.at(r).done && res.at(r).val50) v.v.push_back(*res.at(r).val50);
        row.push_back(v.text());
      }
      t.rows.push_back(row);
    }
    t.note = fmt::format("Each method's AP@0.5 on the {} val split after {} epochs (Adam) at each rate; the tables "
                         "above use lr {:g} for every method. {}.",
                         fd, c_.adapt.epochs, c_.adapt.lr, seeds);
    out.push_back(std::move(t));
  }
  // Communication statistics of every CP label set.
  {
    Table t;
    t.id = "C";
    t.title = "communication and labels of the CP methods";
    t.columns = {"Domain", "Labels", "kB/frame", "labels/frame", "R@0.5", "P@0.5"};
    std::set<int> seen;
    for (std::size_t r = 0; r < runs_.size(); ++r) {
      const Run& run = runs_[r];
      if (!adapt::needs_cp_model(run.method) || run.labels < 0 || !seen.insert(run.labels).second) continue;
      const json& l = res.at(static_cast<int>(r)).labels;
      std::vector<std::string> row{run.domain, stages_[run.labels].name.substr(7)};
      if (l.is_null()) {
        row.insert(row.end(), {"…", "…", "…", "…"});
      } else {
        row.push_back(l.contains("packet_bytes_per_frame") ? fmt::format("{:.0f}", l["packet_bytes_per_frame"].get<double>() / 1000) : "all");
        row.push_back(fmt::format("{:.1f}", l.value("labels_per_frame", 0.0)));
        const json& q = l["quality"];
        for (const char* k : {"recall50", "precision50"}) row.push_back(q.is_object() && q.contains(k) && !q[k].is_null() ? pct(q[k].get<double>()) : "n/a");
      }
      t.rows.push_back(row);
    }
    if (!t.rows.empty()) {
      t.note = "kB/frame: feature packets the learner received (\"all\": every feature, no planner).";
      out.push_back(std::move(t));
    }
  }
  return out;
}

void Runner::write_outputs(bool complete, RunSummary& summary) {
  std::map<int, RunResult> res;
  for (std::size_t r = 0; r < runs_.size(); ++r) res[static_cast<int>(r)] = result_of(static_cast<int>(r));
  json intervals = json::array();
  const std::vector<Table> tabs = tables(res, intervals);
  bool all_done = complete;
  for (const auto& [r, v] : res) all_done = all_done && v.done;

  json j;
  j["format"] = "lde-experiment";
  j["version"] = 1;
  j["name"] = c_.name;
  j["complete"] = all_done;
  j["config"] = to_json(c_);
  j["protocol"] = {{"ap", "BEV rotated IoU, VOC all-point, global sort, learner's own ground truth (DESIGN §11)"},
                   {"split", "test"}, {"test_limit", c_.adapt.test_limit}};
  j["runs"] = json::array();
  for (std::size_t r = 0; r < runs_.size(); ++r) {
    const Run& run = runs_[r];
    const RunResult& v = res[static_cast<int>(r)];
    json e{{"key", stages_[run.adapt].key},
           {"domain", run.domain},
           {"setup", run.setup},
           {"method", std::string(adapt::to_string(run.method))},
           {"seed", run.seed},
           {"variant", variant_json(run.variant)}};
    e["test"] = v.done ? json{{"ap30", v.ap30}, {"ap50", v.ap50}, {"ap70", v.ap70}} : json(nullptr);
    e["val_curve"] = v.curve;
    e["labels"] = v.labels;
    j["runs"].push_back(e);
  }
  j["intervals"] = intervals;
  j["tables"] = json::array();
  for (const auto& t : tabs) j["tables"].push_back(to_json(t));
  summary.results = o_.out / "results.json";
  io::write_file_atomic(summary.results, j.dump(2) + "\n");

  std::string md = fmt::format("# Experiment {}\n\n{}\n\n", c_.name,
                               all_done ? "All stages finished." : "Not finished: cells marked … are still to run "
                                                                   "(rerun the same command to continue).");
  for (const auto& t : tabs) md += to_markdown(t);
  summary.tables = o_.out / "tables.md";
  io::write_file_atomic(summary.tables, md);

  // The report: tables, curves of the focus domain and setup, a picture of one test frame.
  ReportContent rc;
  rc.title = "LDE experiment " + c_.name;
  rc.intro_html = fmt::format(
      "<p>Config <code>{}</code>, profile <code>{}</code>, seeds {}, {} domains, setups {}. {}</p>"
      "<p>Simulated data (the built-in simulator); the paper's numbers come from real datasets, so compare "
      "trends, not values.</p>",
      html_escape(c_.file.string()), html_escape(c_.profile), c_.seeds.size(), c_.domains.size(),
      html_escape(fmt::format("{}", fmt::join(c_.setups, ", "))),
      all_done ? "All stages finished." : "<b>Not finished</b>: cells marked … are still to run.");
  rc.tables = tabs;
  const std::string fd = c_.tables.focus_domain, fs_ = c_.tables.focus_setup;
  for (const char* metric : {"ap50", "ap30"}) {
    std::vector<Series> series;
    for (Method m : c_.methods) {
      auto it = table1_.find({fd, fs_, m});
      if (it == table1_.end() || it->second.empty()) continue;
      const RunResult& v = res[it->second.front()];
      Series s{std::string(adapt::to_string(m)), {}};
      for (const auto& e : v.curve) s.points.push_back({e["epoch"].get<double>(), 100 * e[metric].get<double>()});
      if (!s.points.empty()) series.push_back(std::move(s));
    }
    rc.plots.push_back(svg_line_plot(fmt::format("{} · {}: val {} per epoch (seed {})", fd, fs_,
                                                 metric == std::string("ap50") ? "AP@0.5" : "AP@0.3", c_.seeds.front()),
                                     "epoch", metric == std::string("ap50") ? "AP@0.5 (%)" : "AP@0.3 (%)", series));
  }
  // Fig. 4: pretrained, lde and the best baseline on the first test frame of the focus domain.
  {
    std::vector<std::pair<Method, int>> shown;
    auto first_done = [&](Method m) -> int {
      auto it = table1_.find({fd, fs_, m});
      if (it == table1_.end()) return -1;
      for (int r : it->second)
        if (res[r].done) return r;
      return -1;
    };
    int best = -1;
    double best_ap = -1;
    Method best_m = Method::pretrained;
    for (Method m : c_.methods) {
      if (m == Method::pretrained || m == Method::lde || m == Method::lde_full || m == Method::upper_bound) continue;
      const int r = first_done(m);
      if (r >= 0 && res[r].ap50 > best_ap) best = r, best_ap = res[r].ap50, best_m = m;
    }
    for (Method m : {Method::pretrained, Method::lde}) {
      if (const int r = first_done(m); r >= 0) shown.push_back({m, r});
    }
    if (best >= 0) shown.push_back({best_m, best});
    const core::Dataset& ds = dataset(data_of_domain_.at(fd));
    const auto idx = ds.split("test");
    if (!idx.empty() && !shown.empty()) {
      const core::Frame frame = ds.frame(idx.front());
      fs::create_directories(o_.out / "figures");
      for (const auto& [m, r] : shown) {
        const io::DetectionSet det = io::read_detections(store_.dir("eval", stages_[runs_[r].eval].key) / "detections.json");
        viz::BevScene scene;
        scene.frame = &frame;
        scene.range = ds.info().bev_range;
        if (const auto* f = det.find(frame.sequence, frame.index)) {
          for (const auto& b : f->boxes)
            if (b.score.value_or(1) >= 0.3) scene.predictions.push_back({b.box, b.score});
        }
        viz::BevRenderOptions ro;
        ro.pixels_per_m = 4;
        ro.title = fmt::format("{} on {} ({}, {} frame {})", adapt::to_string(m), fd, fs_, frame.sequence, frame.index);
        const fs::path png = o_.out / "figures" / fmt::format("{}_{}.png", fd, adapt::to_string(m));
        viz::render_bev_png(scene, png, ro);
        rc.figures.push_back({fmt::format("{}: predictions (score ≥ 0.3) red, ground truth green; test AP@0.5 {:.1f}",
                                          adapt::to_string(m), 100 * res[r].ap50),
                              png});
      }
    }
  }
  summary.report = o_.out / "report.html";
  write_report(rc, summary.report);
  summary.complete = all_done;
}

}  // namespace

RunSummary run_experiment(const ExperimentConfig& config, const RunOptions& options) {
  if (options.out.empty()) throw UsageError("lde experiment: no output directory (--out)");
  Runner runner(config, options);
  return runner.execute();
}

}  // namespace lde::experiment
