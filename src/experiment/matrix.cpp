#include "matrix.hpp"

#include <fmt/format.h>

#include <algorithm>

#include "lde/adapt/options.hpp"
#include "lde/core/digest.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/options_json.hpp"
#include "stages.hpp"

namespace lde::experiment {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;
using pipeline::stage_key;

json to_json(const Variant& v) {
  json j{{"sharing", v.sharing},
         {"budget_ms", v.budget_ms},
         {"tau", v.tau},
         {"eps", v.eps},
         {"curriculum", v.curriculum}};
  j["fov"] = v.fov ? json(*v.fov) : json(nullptr);
  if (v.lr) j["lr"] = *v.lr;
  return j;
}

const std::vector<int>* Matrix::cell(const std::string& domain, const std::string& setup,
                                     std::string_view method) const {
  const auto it = table1.find({domain, setup, std::string(method)});
  return it == table1.end() ? nullptr : &it->second;
}

adapt::LabelOptions label_options(const ExperimentConfig& c, const Run& r) {
  adapt::LabelOptions lo = c.labels;
  lo.sharing = r.variant.sharing;
  lo.budget_ms = r.variant.budget_ms;
  lo.score_threshold = r.variant.tau;
  lo.fov_filter = r.variant.fov;
  lo.filter.fov.eps.eps_max = r.variant.eps[0];
  lo.filter.fov.eps.eps_min = r.variant.eps[1];
  // The random policy's draw differs per seed; every other label set is the same for all seeds.
  if (adapt::effective_sharing(*r.method, lo) == "random") lo.share_seed = r.seed;
  return lo;
}

adapt::AdaptOptions adapt_options(const ExperimentConfig& c, const Run& r) {
  adapt::AdaptOptions ao = c.adapt;
  ao.lr = r.variant.lr.value_or(c.adapt.lr);
  ao.curriculum = r.variant.curriculum;
  ao.seed = r.seed;
  ao.st_labels = label_options(c, r);
  return ao;
}

Variant base_variant(const ExperimentConfig& c) {
  Variant v;
  v.sharing = c.labels.sharing;
  v.budget_ms = c.labels.budget_ms;
  v.tau = c.labels.score_threshold;
  v.eps = {c.labels.filter.fov.eps.eps_max, c.labels.filter.fov.eps.eps_min};
  v.fov = c.labels.fov_filter;
  v.curriculum = c.adapt.curriculum;
  return v;
}

namespace {

double stage_rate(const std::string& profile, double tiny, double quick, double paper) {
  return profile == "tiny" ? tiny : profile == "paper" ? paper : quick;
}

sim::SimOptions sim_options(const SimData& d) {
  sim::SimOptions so = sim::default_options(d.preset, d.seed);
  if (d.sequences > 0) so.sequences = d.sequences;
  if (d.frames > 0) so.frames_per_sequence = d.frames;
  return so;
}

json data_recipe(const sim::SimOptions& so) {
  return {{"preset", so.preset},
          {"seed", so.seed},
          {"sequences", so.sequences},
          {"frames", so.frames_per_sequence}};
}

/// Builds the stages of the matrix into the workspace's plan, each once.
class Planner {
 public:
  explicit Planner(Workspace& ws) : ws_(ws), c_(ws.config) { load_manifest(); }
  Matrix build();

 private:
  void load_manifest();
  fs::path shipped_model(const json& recipe) const;
  int data_stage(const SimData& d);
  json source_recipe(const std::string& setup) const;
  int source_stage(const std::string& setup);
  int cp_stage();
  int labels_stage(const Run& r);
  int run_index(Run r);
  int add_run(const std::string& domain, const std::string& setup, std::string_view method,
              std::uint64_t seed, const Variant& v);
  /// Adaptation frames of a domain's data stage (for estimates).
  double train_frames(int data) const {
    const json& w = ws_.plan[data].what;
    const double n = 0.8 * w["sequences"].get<double>() * w["frames"].get<double>();
    return c_.adapt.limit ? std::min<double>(n, c_.adapt.limit) : n;
  }

  Workspace& ws_;
  const ExperimentConfig& c_;
  json manifest_ = json::array();
  fs::path models_dir_;
  Matrix m_;
  std::map<std::string, int> setup_stage_;
  int cp_stage_ = -1, source_data_ = -1, cp_data_ = -1;
  std::map<int, int> run_of_eval_;
};

void Planner::load_manifest() {
  const RunOptions& o = ws_.options;
  models_dir_ =
      o.models_dir.empty() ? c_.file.parent_path() / ".." / ".." / "models" : o.models_dir;
  const fs::path m = models_dir_ / "manifest.json";
  if (!fs::exists(m)) {
    log().debug("no shipped models ({} not found)", m.string());
    return;
  }
  const json j = pipeline::read_json(m);
  if (!j.contains("models") || !j["models"].is_array())
    throw DataError(m.string(), "models", "must be a list");
  manifest_ = j["models"];
}

fs::path Planner::shipped_model(const json& recipe) const {
  fs::path shipped;
  if (ws_.options.retrain) return shipped;
  for (const auto& m : manifest_) {
    if (m.value("recipe", json()) != recipe) continue;
    const fs::path f = models_dir_ / m.at("file").get<std::string>();
    if (fs::exists(f) && core::file_digest(f) == m.value("fnv1a64", "")) {
      shipped = f;
    } else {
      log().warn("shipped model {} is missing or does not match its checksum: training it",
                 f.string());
    }
  }
  if (shipped.empty()) log().debug("no shipped model for recipe {}", recipe.dump());
  return shipped;
}

int Planner::data_stage(const SimData& d) {
  const sim::SimOptions so = sim_options(d);
  pipeline::Stage s;
  s.kind = "data";
  s.what = data_recipe(so);
  s.what["noise"] = so.noise;
  s.key = stage_key(s.what);
  s.name = fmt::format("simulate {} seed {} ({} sequences × {} frames)", so.preset, so.seed,
                       so.sequences, so.frames_per_sequence);
  s.estimate_s =
      0.06 * so.sequences * so.frames_per_sequence;  // measured: 120 v2xsim frames in 7 s
  s.run = [&ws = ws_, so](const fs::path& dir) { return stages::simulate(ws, so, dir); };
  return ws_.plan.add(std::move(s));
}

json Planner::source_recipe(const std::string& setup) const {
  std::int64_t steps = 0;
  for (const auto& [name, st] : c_.source.setups)
    if (name == setup) steps = st;
  return {{"kind", "pointpillars"},
          {"profile", c_.profile},
          {"profile_fnv1a64", ws_.profile_digest},
          {"data", data_recipe(sim_options(c_.source.data))},
          {"split", "train"},
          {"epochs", c_.source.epochs},
          {"steps", steps}};
}

int Planner::source_stage(const std::string& setup) {
  if (auto it = setup_stage_.find(setup); it != setup_stage_.end()) return it->second;
  const json recipe = source_recipe(setup);
  pipeline::Stage s;
  s.kind = "source";
  s.what = recipe;
  if (ws_.options.retrain)
    s.what["retrain"] = true;  // a model of our own, never mixed with a shipped one
  s.key = stage_key(s.what);
  const std::int64_t steps = recipe["steps"].get<std::int64_t>();
  s.name = fmt::format("source detector {} ({} steps of {})", setup, steps, c_.profile);
  s.shipped = shipped_model(recipe);
  if (s.shipped.empty()) {
    if (source_data_ < 0) source_data_ = data_stage(c_.source.data);
    s.estimate_s = steps * stage_rate(c_.profile, 0.03, 0.15, 3.6);
    json run_id = s.what;
    run_id.erase("steps");
    const fs::path work = ws_.store.root() / "source-run" / stage_key(run_id) / "model.pt";
    const int data = source_data_;
    // Inputs its options name by recipe, not by key: its data, and the setups planned before it
    // that continue the same training run (they share `work`, so they must not run side by side).
    s.deps.push_back(data);
    for (const auto& [other, j] : setup_stage_)
      if (ws_.plan[j].shipped.empty() && ws_.plan[j].kind == "source") s.deps.push_back(j);
    s.run = [&ws = ws_, data, steps, work](const fs::path& dir) {
      return stages::train_source(ws, data, steps, work, dir);
    };
  }
  const int i = ws_.plan.add(std::move(s));
  setup_stage_[setup] = i;
  return i;
}

int Planner::cp_stage() {
  if (cp_stage_ >= 0) return cp_stage_;
  json recipe{{"kind", "cp"},
              {"profile", c_.profile},
              {"profile_fnv1a64", ws_.profile_digest},
              {"data", data_recipe(sim_options(c_.cp.data))},
              {"split", "train"},
              {"epochs", c_.cp.epochs},
              {"init", source_recipe(c_.cp.init_setup)},
              {"stages", json::array()}};
  // One stage per learning-rate stage, each keyed by the recipe up to it. The latest stage that
  // models/ ships is taken as is, and only the stages after it are planned.
  std::vector<pipeline::Stage> planned;
  std::size_t first = 0;
  for (std::size_t k = 0; k < c_.cp.stages.size(); ++k) {
    recipe["stages"].push_back({{"lr", c_.cp.stages[k].lr}, {"steps", c_.cp.stages[k].steps}});
    pipeline::Stage s;
    s.kind = "cp";
    s.what = recipe;
    if (ws_.options.retrain) s.what["retrain"] = true;
    s.key = stage_key(s.what);
    s.name = fmt::format("CP teacher, stage {}/{} (lr {:g}, {} steps)", k + 1, c_.cp.stages.size(),
                         c_.cp.stages[k].lr, c_.cp.stages[k].steps);
    s.shipped = shipped_model(recipe);
    if (!s.shipped.empty()) first = k;
    planned.push_back(std::move(s));
  }
  if (planned[first].shipped.empty()) first = 0;
  int previous = -1;
  for (std::size_t k = first; k < planned.size(); ++k) {
    pipeline::Stage s = std::move(planned[k]);
    if (s.shipped.empty()) {
      const CpStage st = c_.cp.stages[k];
      s.estimate_s = st.steps * stage_rate(c_.profile, 0.05, 1.2, 20);
      s.partial = "cp.pt";
      // Its input: the previous stage's model, or the source detector for the first.
      const int init_stage = previous >= 0 ? previous : source_stage(c_.cp.init_setup);
      if (cp_data_ < 0) cp_data_ = data_stage(c_.cp.data);
      const int data = cp_data_;
      s.deps = {init_stage, data};  // named by recipe in its options, not by key
      s.run = [&ws = ws_, st, init_stage, data](const fs::path& dir) {
        return stages::train_cp(ws, st, init_stage, data, dir);
      };
    }
    previous = ws_.plan.add(std::move(s));
  }
  cp_stage_ = previous;
  return cp_stage_;
}

int Planner::labels_stage(const Run& r) {
  const adapt::AdaptMethod& m = *r.method;
  const adapt::MethodTraits& traits = m.traits();
  const int data = m_.data_of_domain.at(r.domain);
  pipeline::Stage s;
  s.kind = "labels";
  s.what = {
      {"method", std::string(m.name())}, {"data", ws_.plan[data].key}, {"limit", c_.adapt.limit}};
  const int model = traits.learner_model ? source_stage(r.setup) : -1;
  if (model >= 0) s.what["model"] = ws_.plan[model].key;
  const int cp = traits.cp_model ? cp_stage() : -1;
  if (cp >= 0) s.what["cp"] = ws_.plan[cp].key;
  s.what["options"] = opt::to_json(label_options(c_, r));  // every option of the labels
  std::string detail;
  if (cp >= 0) {
    detail = fmt::format(" (T {:g} ms, τ {:g}", r.variant.budget_ms, r.variant.tau);
    if (!r.variant.sharing.empty()) detail += ", " + r.variant.sharing;
    if (r.variant.fov && !*r.variant.fov) detail += ", no FoV filter";
    if (r.variant.eps != base_variant(c_).eps)
      detail += fmt::format(", ε {:g}/{:g}", r.variant.eps[0], r.variant.eps[1]);
    detail += ")";
  } else if (model >= 0) {
    detail = " from " + r.setup;
  }
  s.key = stage_key(s.what);
  s.name = fmt::format("labels {} on {}{}", m.name(), r.domain, detail);
  s.estimate_s = train_frames(data) * (cp >= 0 ? stage_rate(c_.profile, 0.05, 0.35, 4) : 0.05);
  s.run = [&ws = ws_, r, data, model, cp](const fs::path& dir) {
    return stages::make_labels(ws, r, data, model, cp, dir);
  };
  return ws_.plan.add(std::move(s));
}

int Planner::run_index(Run r) {
  const adapt::AdaptMethod& m = *r.method;
  const adapt::MethodTraits& traits = m.traits();
  if (!traits.fine_tunes) r.seed = c_.seeds.front();  // deterministic methods: one run
  if (traits.target_labels) r.labels = labels_stage(r);
  const int model = source_stage(r.setup);
  const int data = m_.data_of_domain.at(r.domain);
  const pipeline::Plan& plan = ws_.plan;
  pipeline::Stage a;
  a.kind = "adapt";
  a.what = {
      {"method", std::string(m.name())}, {"model", plan[model].key}, {"data", plan[data].key}};
  if (r.labels >= 0) a.what["labels"] = plan[r.labels].key;
  // Every option of the run (the key's); its seed only where it changes something.
  nlohmann::ordered_json options = opt::to_json(adapt_options(c_, r));
  if (!traits.fine_tunes) options.erase("seed");
  a.what["options"] = options;
  int source_data = -1;
  if (traits.source_data) {
    if (source_data_ < 0) source_data_ = data_stage(c_.source.data);
    source_data = source_data_;
    a.what["source_data"] = plan[source_data].key;
  }
  a.key = stage_key(a.what);
  a.name = fmt::format(
      "adapt {} {} {}{}{}{}", r.domain, r.setup, m.name(),
      traits.fine_tunes ? fmt::format(" seed {}", r.seed) : "",
      r.variant.lr ? fmt::format(" lr {:g}", *r.variant.lr) : "",
      r.labels >= 0 && traits.cp_model ? " [" + plan[r.labels].name.substr(7) + "]" : "");
  a.partial = traits.fine_tunes ? "model.pt" : "";
  const double frames =
      train_frames(source_data >= 0 ? source_data : data);  // SN fine-tunes on source frames
  const double batch = c_.adapt.batch_size.value_or(ws_.profile.train.batch_size);
  a.estimate_s = traits.fine_tunes
                     ? c_.adapt.epochs * (frames / batch * stage_rate(c_.profile, 0.03, 0.15, 3.6) +
                                          (c_.adapt.val_limit ? c_.adapt.val_limit : 12) * 0.05)
                     : frames * 0.05;
  const int labels = r.labels;
  a.run = [&ws = ws_, r, model, data, labels, source_data](const fs::path& dir) {
    return stages::adapt(ws, r, model, data, labels, source_data, dir);
  };
  r.adapt = ws_.plan.add(std::move(a));

  pipeline::Stage e;
  e.kind = "eval";
  e.what = {{"adapt", plan[r.adapt].key}, {"split", "test"}, {"limit", c_.adapt.test_limit}};
  e.key = stage_key(e.what);
  e.name = "test " + plan[r.adapt].name.substr(6);
  e.estimate_s = (c_.adapt.test_limit ? c_.adapt.test_limit : 100) * 0.05;
  const int adapt_stage = r.adapt;
  e.run = [&ws = ws_, adapt_stage, data](const fs::path& dir) {
    return stages::evaluate(ws, adapt_stage, data, dir);
  };
  r.eval = ws_.plan.add(std::move(e));
  if (auto it = run_of_eval_.find(r.eval); it != run_of_eval_.end()) return it->second;
  m_.runs.push_back(r);
  return run_of_eval_[r.eval] = static_cast<int>(m_.runs.size()) - 1;
}

int Planner::add_run(const std::string& domain, const std::string& setup, std::string_view method,
                     std::uint64_t seed, const Variant& v) {
  Run r;
  r.domain = domain;
  r.setup = setup;
  r.method = &adapt::method_from_string(method);
  r.seed = seed;
  r.variant = v;
  return run_index(r);
}

Matrix Planner::build() {
  for (const auto& [name, d] : c_.domains) m_.data_of_domain[name] = data_stage(d);
  const Variant base = base_variant(c_);
  const auto has = [&](std::string_view name) {
    return std::any_of(c_.methods.begin(), c_.methods.end(),
                       [&](const auto* m) { return m->name() == name; });
  };
  // Table I: every method × domain × setup × seed, in the order a partial run is most useful in:
  // seed by seed, the focus setup first (Tables III–V use it too), within a setup the paper's
  // central comparison first (pretrained, lde, upper-bound, cp4adaptation), then the other rows.
  std::vector<std::string> setups{c_.tables.focus_setup};
  for (const auto& s : c_.setups)
    if (s != c_.tables.focus_setup) setups.push_back(s);
  std::vector<std::string> order;
  for (const char* m : {"pretrained", "lde", "upper-bound", "cp4adaptation"})
    if (has(m)) order.emplace_back(m);
  for (const auto* m : c_.methods)
    if (std::find(order.begin(), order.end(), m->name()) == order.end())
      order.emplace_back(m->name());
  const std::string fd = c_.tables.focus_domain, fs_ = c_.tables.focus_setup;
  // Seed by seed, every table: a run stopped after its first seed has all five tables with one
  // seed rather than Table I with three and nothing else.
  for (auto seed : c_.seeds) {
    for (const auto& [d, data] : c_.domains) {
      for (const auto& s : setups) {
        for (const auto& m : order) {
          const int i = add_run(d, s, m, seed, base);
          auto& cell = m_.table1[{d, s, m}];
          if (std::find(cell.begin(), cell.end(), i) == cell.end()) cell.push_back(i);
        }
      }
    }
    if (!has("lde")) continue;
    // Table III: LDE with one component off at a time (paper Table III), and the full method.
    if (c_.tables.ablation) {
      Variant no_ccl = base, no_fov = base, random = base;
      no_ccl.curriculum = false;
      no_fov.fov = false;
      random.sharing = "random";
      m_.ablation["1,1,0"].push_back(add_run(fd, fs_, "lde", seed, no_ccl));
      m_.ablation["1,0,1"].push_back(add_run(fd, fs_, "lde", seed, no_fov));
      m_.ablation["0,1,1"].push_back(add_run(fd, fs_, "lde", seed, random));
      m_.ablation["1,1,1"].push_back(add_run(fd, fs_, "lde", seed, base));
    }
    // Table IV: the budget T, every domain.
    for (const auto& [d, data] : c_.domains) {
      for (double t : c_.tables.budgets_ms) {
        Variant v = base;
        v.budget_ms = t;
        m_.budget[{d, t}].push_back(add_run(d, fs_, "lde", seed, v));
      }
    }
    // Learning-rate sensitivity on the focus domain and setup.
    for (double lr : c_.tables.lrs) {
      for (const std::string_view m : kLrTableMethods) {
        if (!has(m)) continue;
        Variant v = base;
        if (lr != c_.adapt.lr) v.lr = lr;  // the config's own rate is Table I's run
        m_.lr[{std::string(m), lr}].push_back(add_run(fd, fs_, m, seed, v));
      }
    }
    // Table V: τ × (ε_max, ε_min) on the focus domain.
    for (double tau : c_.tables.taus) {
      for (const auto& eps : c_.tables.eps) {
        Variant v = base;
        v.tau = tau;
        v.eps = eps;
        m_.tau_eps[{tau, eps[0], eps[1]}].push_back(add_run(fd, fs_, "lde", seed, v));
      }
    }
  }
  return std::move(m_);
}

}  // namespace

Matrix plan_matrix(Workspace& ws) { return Planner(ws).build(); }

}  // namespace lde::experiment
