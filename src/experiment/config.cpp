#include "lde/experiment/config.hpp"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "lde/adapt/options.hpp"
#include "lde/core/error.hpp"
#include "lde/core/options_json.hpp"
#include "lde/io/options_yaml.hpp"
#include "lde/nn/config.hpp"
#include "lde/sim/presets.hpp"

namespace lde::experiment {
namespace {

// A strict reader: every map lists its keys, every value is converted with its path and line.
class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const YAML::Node& n, const std::string& path,
                         const std::string& reason) const {
    const auto mark = n.Mark();
    const std::string where = mark.line >= 0 ? fmt::format(" (line {})", mark.line + 1) : "";
    throw ConfigError(source_, path, reason + where);
  }

  /// Checks that `n` is a map whose keys are all in `known`.
  void map(const YAML::Node& n, const std::string& path,
           std::initializer_list<const char*> known) const {
    if (!n.IsMap()) fail(n, path.empty() ? "(top level)" : path, "must be a map");
    for (const auto& kv : n) {
      const std::string k = kv.first.as<std::string>();
      if (std::none_of(known.begin(), known.end(), [&](const char* c) { return k == c; })) {
        std::string list;
        for (const char* c : known) list += (list.empty() ? "" : ", ") + std::string(c);
        fail(kv.first, join(path, k), "unknown key (known here: " + list + ")");
      }
    }
  }

  static std::string join(const std::string& path, const std::string& key) {
    return path.empty() ? key : path + "." + key;
  }

  template <class T>
  T as(const YAML::Node& n, const std::string& path, const char* what) const {
    try {
      return n.as<T>();
    } catch (const YAML::Exception&) {
      fail(n, path, std::string("must be ") + what);
    }
  }

  /// Reads `key` of map `n` into `out` when present (required: an error when absent).
  template <class T>
  void get(const YAML::Node& n, const std::string& path, const char* key, T& out,
           bool required = false) const {
    const YAML::Node v = n[key];
    if (!v) {
      if (required) fail(n, join(path, key), "is required");
      return;
    }
    out = value<T>(v, join(path, key));
  }

  template <class T>
  T value(const YAML::Node& v, const std::string& path) const {
    if constexpr (std::is_same_v<T, bool>) {
      return as<bool>(v, path, "true or false");
    } else if constexpr (std::is_same_v<T, std::string>) {
      if (!v.IsScalar()) fail(v, path, "must be a string");
      return v.as<std::string>();
    } else if constexpr (std::is_floating_point_v<T>) {
      const double d = as<double>(v, path, "a number");
      if (!std::isfinite(d)) fail(v, path, "must be finite");
      return d;
    } else if constexpr (std::is_integral_v<T>) {
      const long long i = as<long long>(v, path, "an integer");
      if (std::is_unsigned_v<T> && i < 0) fail(v, path, "must be >= 0");
      return static_cast<T>(i);
    } else {
      static_assert(sizeof(T) == 0, "unsupported type");
    }
  }

  template <class T>
  std::vector<T> list(const YAML::Node& v, const std::string& path) const {
    if (!v.IsSequence()) fail(v, path, "must be a list");
    std::vector<T> out;
    for (std::size_t i = 0; i < v.size(); ++i)
      out.push_back(value<T>(v[i], fmt::format("{}[{}]", path, i)));
    return out;
  }

  const std::string& source() const { return source_; }

 private:
  std::string source_;
};

SimData sim_data(const Reader& r, const YAML::Node& n, const std::string& path) {
  r.map(n, path, {"preset", "seed", "sequences", "frames"});
  SimData d;
  r.get(n, path, "preset", d.preset, true);
  const auto& names = sim::preset_names();
  if (std::find(names.begin(), names.end(), d.preset) == names.end()) {
    r.fail(n["preset"], Reader::join(path, "preset"),
           "unknown preset '" + d.preset + "' (source, v2xsim, dair)");
  }
  r.get(n, path, "seed", d.seed);
  r.get(n, path, "sequences", d.sequences);
  r.get(n, path, "frames", d.frames);
  if (d.sequences < 0)
    r.fail(n["sequences"], Reader::join(path, "sequences"),
           "must be >= 0 (0: the preset's default)");
  if (d.frames < 0 || d.frames > 50)
    r.fail(n["frames"], Reader::join(path, "frames"),
           "must be in [0, 50] (0: the preset's default)");
  return d;
}

void check_positive(const Reader& r, const YAML::Node& n, const std::string& path, double v) {
  if (!(v > 0)) r.fail(n, path, fmt::format("must be > 0, got {}", v));
}

/// source: the one training run of the source detector and its setups.
void read_source(const Reader& r, const YAML::Node& root, ExperimentConfig& c) {
  const YAML::Node n = root["source"];
  if (!n) r.fail(root, "source", "is required");
  r.map(n, "source", {"data", "epochs", "setups"});
  if (n["data"]) c.source.data = sim_data(r, n["data"], "source.data");
  r.get(n, "source", "epochs", c.source.epochs);
  if (c.source.epochs <= 0) r.fail(n["epochs"], "source.epochs", "must be > 0");
  const YAML::Node s = n["setups"];
  if (!s || !s.IsMap() || s.size() == 0)
    r.fail(n, "source.setups", "must map each setup name to its step count");
  for (const auto& kv : s) {
    const std::string name = kv.first.as<std::string>();
    const auto steps = r.value<std::int64_t>(kv.second, "source.setups." + name);
    if (steps <= 0) r.fail(kv.second, "source.setups." + name, "must be > 0 steps");
    c.source.setups.emplace_back(name, steps);
  }
}

/// cp: the CP teacher's learning-rate stages.
void read_cp(const Reader& r, const YAML::Node& root, ExperimentConfig& c) {
  const YAML::Node n = root["cp"];
  if (!n) r.fail(root, "cp", "is required");
  r.map(n, "cp", {"data", "epochs", "init_setup", "stages"});
  c.cp.data = c.source.data;
  if (n["data"]) c.cp.data = sim_data(r, n["data"], "cp.data");
  r.get(n, "cp", "epochs", c.cp.epochs);
  if (c.cp.epochs <= 0) r.fail(n["epochs"], "cp.epochs", "must be > 0");
  r.get(n, "cp", "init_setup", c.cp.init_setup);
  const YAML::Node s = n["stages"];
  if (!s || !s.IsSequence() || s.size() == 0)
    r.fail(n, "cp.stages", "must list the stages ({lr, steps})");
  for (std::size_t i = 0; i < s.size(); ++i) {
    const std::string p = fmt::format("cp.stages[{}]", i);
    r.map(s[i], p, {"lr", "steps"});
    CpStage st;
    r.get(s[i], p, "lr", st.lr, true);
    r.get(s[i], p, "steps", st.steps, true);
    check_positive(r, s[i]["lr"], p + ".lr", st.lr);
    if (st.steps <= 0) r.fail(s[i]["steps"], p + ".steps", "must be > 0");
    c.cp.stages.push_back(st);
  }
}

/// tables: which tables beyond Table I, and their grids.
void read_tables(const Reader& r, const YAML::Node& n, ExperimentConfig& c) {
  r.map(n, "tables",
        {"label_quality", "ablation", "budgets_ms", "taus", "eps", "lrs", "focus_domain",
         "focus_setup"});
  r.get(n, "tables", "label_quality", c.tables.label_quality);
  r.get(n, "tables", "ablation", c.tables.ablation);
  if (n["budgets_ms"]) c.tables.budgets_ms = r.list<double>(n["budgets_ms"], "tables.budgets_ms");
  if (n["taus"]) c.tables.taus = r.list<double>(n["taus"], "tables.taus");
  if (n["lrs"]) c.tables.lrs = r.list<double>(n["lrs"], "tables.lrs");
  for (std::size_t i = 0; i < c.tables.lrs.size(); ++i) {
    if (!(c.tables.lrs[i] > 0 && std::isfinite(c.tables.lrs[i])))
      r.fail(n["lrs"][i], fmt::format("tables.lrs[{}]", i), "must be > 0");
  }
  if (const YAML::Node e = n["eps"]) {
    if (!e.IsSequence()) r.fail(e, "tables.eps", "must be a list of [eps_max, eps_min] pairs");
    c.tables.eps.clear();
    for (std::size_t i = 0; i < e.size(); ++i) {
      const auto pair = r.list<double>(e[i], fmt::format("tables.eps[{}]", i));
      if (pair.size() != 2 || !(pair[0] > 0 && pair[0] <= 1) ||
          !(pair[1] > 0 && pair[1] <= pair[0])) {
        r.fail(e[i], fmt::format("tables.eps[{}]", i),
               "must be [eps_max, eps_min] with 0 < eps_min <= eps_max <= 1");
      }
      c.tables.eps.push_back({pair[0], pair[1]});
    }
  }
  for (std::size_t i = 0; i < c.tables.budgets_ms.size(); ++i) {
    if (!(c.tables.budgets_ms[i] >= 0))
      r.fail(n["budgets_ms"][i], fmt::format("tables.budgets_ms[{}]", i), "must be >= 0");
  }
  for (std::size_t i = 0; i < c.tables.taus.size(); ++i) {
    if (!(c.tables.taus[i] >= 0 && c.tables.taus[i] < 1))
      r.fail(n["taus"][i], fmt::format("tables.taus[{}]", i), "must be in [0, 1)");
  }
  r.get(n, "tables", "focus_domain", c.tables.focus_domain);
  r.get(n, "tables", "focus_setup", c.tables.focus_setup);
}

}  // namespace

ExperimentConfig parse_experiment_config(const std::string& text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source, "(file)",
                      "not valid YAML: " + e.msg + fmt::format(" (line {})", e.mark.line + 1));
  }
  const Reader r(source);
  r.map(root, "",
        {"name", "profile", "seeds", "source", "cp", "domains", "setups", "methods", "adapt",
         "labels", "tables", "bootstrap"});
  ExperimentConfig c;
  c.file = source;
  r.get(root, "", "name", c.name, true);
  r.get(root, "", "profile", c.profile);
  // Resolved now, so that a bad profile is named with this file and key before any work starts.
  try {
    (void)nn::load_profile(c.profile);
  } catch (const Error& e) {
    r.fail(root["profile"], "profile", e.what());
  }
  if (root["seeds"]) {
    c.seeds = r.list<std::uint64_t>(root["seeds"], "seeds");
    if (c.seeds.empty()) r.fail(root["seeds"], "seeds", "needs at least one seed");
    if (std::set<std::uint64_t>(c.seeds.begin(), c.seeds.end()).size() != c.seeds.size()) {
      r.fail(root["seeds"], "seeds", "repeats a seed");
    }
  }

  read_source(r, root, c);
  read_cp(r, root, c);
  // domains
  {
    const YAML::Node n = root["domains"];
    if (!n || !n.IsMap() || n.size() == 0)
      r.fail(root, "domains", "must map each target domain's name to its data");
    for (const auto& kv : n) {
      const std::string name = kv.first.as<std::string>();
      c.domains.emplace_back(name, sim_data(r, kv.second, "domains." + name));
    }
  }
  if (root["setups"]) {
    c.setups = r.list<std::string>(root["setups"], "setups");
  } else {
    for (const auto& [name, steps] : c.source.setups) c.setups.push_back(name);
  }
  {
    const YAML::Node n = root["methods"];
    if (!n) r.fail(root, "methods", "is required (the rows of Table I)");
    const auto names = r.list<std::string>(n, "methods");
    for (std::size_t i = 0; i < names.size(); ++i) {
      try {
        c.methods.push_back(&adapt::method_from_string(names[i]));
      } catch (const UsageError& e) {
        r.fail(n[i], fmt::format("methods[{}]", i), e.what());
      }
    }
    if (c.methods.empty()) r.fail(n, "methods", "needs at least one method");
  }
  // The adaptation and label options through their field lists (include/lde/adapt/options.hpp):
  // every option of a stage can be set here, checked with its bounds.
  if (const YAML::Node n = root["adapt"]) opt::from_yaml(n, c.adapt, source, "adapt");
  if (const YAML::Node n = root["labels"]) opt::from_yaml(n, c.labels, source, "labels");
  if (const YAML::Node n = root["tables"]) read_tables(r, n, c);
  if (const YAML::Node n = root["bootstrap"]) {
    r.map(n, "bootstrap", {"replicates", "seed"});
    r.get(n, "bootstrap", "replicates", c.bootstrap.replicates);
    r.get(n, "bootstrap", "seed", c.bootstrap.seed);
    if (c.bootstrap.replicates < 0)
      r.fail(n["replicates"], "bootstrap.replicates", "must be >= 0 (0: no intervals)");
  }
  if (c.tables.focus_domain.empty()) c.tables.focus_domain = c.domains.front().first;
  if (c.tables.focus_setup.empty() && !c.setups.empty()) c.tables.focus_setup = c.setups.back();
  validate(c);
  return c;
}

ExperimentConfig load_experiment_config(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw ConfigError(file.string(), "(file)", "cannot be read");
  std::stringstream ss;
  ss << in.rdbuf();
  ExperimentConfig c = parse_experiment_config(ss.str(), file.string());
  c.file = file;
  return c;
}

void validate(const ExperimentConfig& c) {
  const std::string src = c.file.string();
  auto has_setup = [&](const std::string& s) {
    return std::any_of(c.source.setups.begin(), c.source.setups.end(),
                       [&](const auto& p) { return p.first == s; });
  };
  if (c.name.empty()) throw ConfigError(src, "name", "must not be empty");
  if (!has_setup(c.cp.init_setup))
    throw ConfigError(src, "cp.init_setup", "'" + c.cp.init_setup + "' is not in source.setups");
  if (c.setups.empty()) throw ConfigError(src, "setups", "needs at least one setup");
  for (std::size_t i = 0; i < c.setups.size(); ++i) {
    if (!has_setup(c.setups[i]))
      throw ConfigError(src, fmt::format("setups[{}]", i),
                        "'" + c.setups[i] + "' is not in source.setups");
  }
  auto has_domain = [&](const std::string& d) {
    return std::any_of(c.domains.begin(), c.domains.end(),
                       [&](const auto& p) { return p.first == d; });
  };
  if (!has_domain(c.tables.focus_domain))
    throw ConfigError(src, "tables.focus_domain",
                      "'" + c.tables.focus_domain + "' is not in domains");
  if (std::find(c.setups.begin(), c.setups.end(), c.tables.focus_setup) == c.setups.end()) {
    throw ConfigError(src, "tables.focus_setup", "'" + c.tables.focus_setup + "' is not in setups");
  }
  const auto has = [&](std::string_view name) {
    return std::any_of(c.methods.begin(), c.methods.end(),
                       [&](const adapt::AdaptMethod* m) { return m->name() == name; });
  };
  const bool has_lde = has("lde");
  if (!has_lde && (c.tables.ablation || !c.tables.budgets_ms.empty() || !c.tables.taus.empty())) {
    throw ConfigError(src, "tables", "Tables III–V vary lde: add lde to methods or turn them off");
  }
  const bool has_lr_method = std::any_of(kLrTableMethods.begin(), kLrTableMethods.end(), has);
  if (!c.tables.lrs.empty() && !has_lr_method) {
    throw ConfigError(src, "tables.lrs",
                      "varies st, cp4adaptation and lde: add one of them to methods or drop lrs");
  }
}

void describe(opt::Fields<AdaptSpec>& f) {
  f.flatten_base<adapt::AdaptOptions>();
  f("test_limit", &AdaptSpec::test_limit, "first N test frames (0: all)");
}

nlohmann::ordered_json to_json(const SimData& d) {
  nlohmann::ordered_json j;
  j["preset"] = d.preset;
  j["seed"] = d.seed;
  j["sequences"] = d.sequences;
  j["frames"] = d.frames;
  return j;
}

nlohmann::ordered_json to_json(const ExperimentConfig& c) {
  nlohmann::ordered_json j;
  j["name"] = c.name;
  j["profile"] = c.profile;
  j["seeds"] = c.seeds;
  j["source"]["data"] = to_json(c.source.data);
  j["source"]["epochs"] = c.source.epochs;
  for (const auto& [name, steps] : c.source.setups) j["source"]["setups"][name] = steps;
  j["cp"]["data"] = to_json(c.cp.data);
  j["cp"]["epochs"] = c.cp.epochs;
  j["cp"]["init_setup"] = c.cp.init_setup;
  for (const auto& s : c.cp.stages) j["cp"]["stages"].push_back({{"lr", s.lr}, {"steps", s.steps}});
  for (const auto& [name, d] : c.domains) j["domains"][name] = to_json(d);
  j["setups"] = c.setups;
  for (const auto* m : c.methods) j["methods"].push_back(std::string(m->name()));
  j["adapt"] = opt::to_json(c.adapt);
  j["labels"] = opt::to_json(c.labels);
  j["tables"] = {{"label_quality", c.tables.label_quality},
                 {"ablation", c.tables.ablation},
                 {"budgets_ms", c.tables.budgets_ms},
                 {"taus", c.tables.taus},
                 {"eps", c.tables.eps},
                 {"lrs", c.tables.lrs},
                 {"focus_domain", c.tables.focus_domain},
                 {"focus_setup", c.tables.focus_setup}};
  j["bootstrap"] = {{"replicates", c.bootstrap.replicates}, {"seed", c.bootstrap.seed}};
  return j;
}

std::string describe(const SimData& d) {
  return fmt::format("sim:{}:{} ({}×{})", d.preset, d.seed,
                     d.sequences ? std::to_string(d.sequences) : "default",
                     d.frames ? std::to_string(d.frames) : "default");
}

}  // namespace lde::experiment
