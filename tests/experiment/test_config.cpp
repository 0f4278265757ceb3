#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "lde/core/error.hpp"
#include "lde/experiment/config.hpp"
#include "lde/experiment/report.hpp"

namespace lde::experiment {
namespace {

const char* kMinimal = R"(name: t
profile: tiny
source:
  setups: {setup1: 2, setup2: 4}
cp:
  stages: [{lr: 0.001, steps: 2}]
domains:
  v2xsim: {preset: v2xsim, sequences: 10, frames: 1}
methods: [pretrained, lde]
)";

ConfigError error_of(const std::string& yaml) {
  try {
    (void)parse_experiment_config(yaml, "x.yaml");
  } catch (const ConfigError& e) {
    return e;
  }
  ADD_FAILURE() << "no ConfigError for:\n" << yaml;
  return ConfigError("", "", "");
}

TEST(ExperimentConfig, MinimalFileTakesThePapersDefaults) {
  const ExperimentConfig c = parse_experiment_config(kMinimal, "x.yaml");
  EXPECT_EQ(c.name, "t");
  EXPECT_EQ(c.seeds, std::vector<std::uint64_t>{0});
  ASSERT_EQ(c.source.setups.size(), 2u);
  EXPECT_EQ(c.source.setups[1].second, 4);
  EXPECT_EQ(c.setups, (std::vector<std::string>{"setup1", "setup2"}));  // every setup by default
  EXPECT_EQ(c.cp.data.preset, "source");
  EXPECT_EQ(c.adapt.epochs, 10);
  EXPECT_DOUBLE_EQ(c.adapt.lr, 1e-5);
  EXPECT_DOUBLE_EQ(c.labels.budget_ms, 300);
  EXPECT_EQ(c.tables.budgets_ms, (std::vector<double>{10, 30, 100, 300, 500}));
  EXPECT_EQ(c.tables.focus_domain, "v2xsim");
  EXPECT_EQ(c.tables.focus_setup, "setup2");
  ASSERT_EQ(c.methods.size(), 2u);
  EXPECT_EQ(c.methods[1]->name(), "lde");
}

// Every option of the labels and of the adaptation is an experiment key, checked with its bounds
// (include/lde/adapt/options.hpp), and written back by to_json (results.json's config).
TEST(ExperimentConfig, EveryStageOptionIsAKey) {
  const ExperimentConfig c = parse_experiment_config(std::string(kMinimal) + R"(adapt:
  epochs: 4
  schedule: [{epochs: 2, tau: 0.6}, {epochs: 2, tau: 0.3}]
  ignore_below_tau: false
  test_limit: 7
labels:
  budget_ms: inf
  sharing: where2comm
  filter: {fov: {eps: {eps_max: 0.9, eps_min: 0.7}}}
  cpd: {cluster: {radius_m: 0.7}}
  dota: {max_outer: 0.2}
  st_positive: 0.7
)", "x.yaml");
  ASSERT_EQ(c.adapt.schedule.size(), 2u);
  EXPECT_DOUBLE_EQ(c.adapt.schedule[1].tau, 0.3);
  EXPECT_FALSE(c.adapt.ignore_below_tau);
  EXPECT_EQ(c.adapt.test_limit, 7u);
  EXPECT_TRUE(std::isinf(c.labels.budget_ms));
  EXPECT_EQ(c.labels.sharing, "where2comm");
  EXPECT_DOUBLE_EQ(c.labels.filter.fov.eps.eps_min, 0.7);
  EXPECT_DOUBLE_EQ(c.labels.cpd.cluster.radius_m, 0.7);
  EXPECT_DOUBLE_EQ(c.labels.st_positive, 0.7);
  const auto j = to_json(c);
  EXPECT_EQ(j["labels"]["budget_ms"], "inf");
  EXPECT_EQ(j["adapt"]["schedule"][0]["tau"], 0.6);
  EXPECT_EQ(j["adapt"]["test_limit"], 7);
  EXPECT_EQ(j["labels"]["filter"]["fov"]["eps"]["eps_max"], 0.9);

  const ConfigError e = error_of(std::string(kMinimal) + "adapt:\n  schedule: [{epochs: 0, tau: 0.5}]\n");
  EXPECT_EQ(e.key(), "adapt.schedule[0].epochs");
  EXPECT_NE(std::string(e.what()).find("line 11"), std::string::npos) << e.what();
  EXPECT_EQ(error_of(std::string(kMinimal) + "labels: {st_positive: 0.1, st_ignore: 0.2}\n").key(), "labels.st_ignore");
  EXPECT_EQ(error_of(std::string(kMinimal) + "labels: {filter: {min_score: 0.3}}\n").key(), "labels.filter.min_score");
  EXPECT_EQ(error_of(std::string(kMinimal) + "labels: {sharing: best}\n").key(), "labels.sharing");
  EXPECT_EQ(error_of(std::string(kMinimal) + "labels: {cpd: {cluster: {radius: 1}}}\n").key(), "labels.cpd.cluster.radius");
}

TEST(ExperimentConfig, UnknownKeysAreNamedWithTheirLine) {
  const ConfigError e = error_of(std::string(kMinimal) + "adapt: {epochs: 2, lrr: 0.1}\n");
  EXPECT_EQ(e.source(), "x.yaml");
  EXPECT_EQ(e.key(), "adapt.lrr");
  EXPECT_NE(std::string(e.what()).find("line 10"), std::string::npos) << e.what();
  EXPECT_EQ(error_of(std::string(kMinimal) + "extra: 1\n").key(), "extra");
  EXPECT_EQ(error_of(std::string(kMinimal) + "tables: {focus: v2xsim}\n").key(), "tables.focus");
}

TEST(ExperimentConfig, BadValuesAreNamed) {
  EXPECT_EQ(error_of(std::string(kMinimal) + "adapt: {lr: 0}\n").key(), "adapt.lr");
  EXPECT_EQ(error_of(std::string(kMinimal) + "adapt: {epochs: ten}\n").key(), "adapt.epochs");
  EXPECT_EQ(error_of(std::string(kMinimal) + "seeds: [1, 1]\n").key(), "seeds");
  EXPECT_EQ(error_of(std::string(kMinimal) + "labels: {tau: 1.5}\n").key(), "labels.tau");
  EXPECT_EQ(error_of(std::string(kMinimal) + "tables: {eps: [[0.8, 0.9]]}\n").key(),
            "tables.eps[0]");
  EXPECT_EQ(error_of(std::string(kMinimal) + "tables: {lrs: [1.0e-5, -1]}\n").key(),
            "tables.lrs[1]");
  EXPECT_EQ(error_of(std::string(kMinimal) + "setups: [setup3]\n").key(), "setups[0]");
  std::string bad_method = kMinimal;
  bad_method.replace(bad_method.find("lde]"), 3, "ldx");
  EXPECT_EQ(error_of(bad_method).key(), "methods[1]");
  std::string bad_preset = kMinimal;
  bad_preset.replace(bad_preset.find("preset: v2xsim"), 14, "preset: mars");
  EXPECT_EQ(error_of(bad_preset).key(), "domains.v2xsim.preset");
  EXPECT_EQ(error_of("name: [unclosed\n").key(), "(file)");
  // The profile is resolved while the config loads (the malformed-file campaign found a number
  // there reported as a usage error naming neither file nor key).
  std::string bad_profile = kMinimal;
  bad_profile.replace(bad_profile.find("profile: tiny"), 13, "profile: 2147483648");
  const ConfigError p = error_of(bad_profile);
  EXPECT_EQ(p.source(), "x.yaml");
  EXPECT_EQ(p.key(), "profile");
  EXPECT_NE(std::string(p.what()).find("unknown profile '2147483648'"), std::string::npos)
      << p.what();
  EXPECT_NE(std::string(p.what()).find("line 2"), std::string::npos) << p.what();
}

TEST(ExperimentConfig, MissingSectionsAreRequired) {
  std::string no_methods = kMinimal;
  no_methods.erase(no_methods.find("methods:"));
  EXPECT_EQ(error_of(no_methods).key(), "methods");
  std::string no_cp = kMinimal;
  const auto a = no_cp.find("cp:");
  no_cp.erase(a, no_cp.find("domains:") - a);
  EXPECT_EQ(error_of(no_cp).key(), "cp");
}

TEST(ExperimentConfig, TablesThatVaryLdeNeedIt) {
  std::string no_lde = kMinimal;
  no_lde.replace(no_lde.find(", lde]"), 6, "]");
  EXPECT_EQ(error_of(no_lde).key(), "tables");
  EXPECT_NO_THROW(parse_experiment_config(
      no_lde + "tables: {ablation: false, budgets_ms: [], taus: []}\n", "x.yaml"));
  // The learning-rate table varies st, cp4adaptation and lde: it needs one of them.
  EXPECT_EQ(
      error_of(no_lde + "tables: {ablation: false, budgets_ms: [], taus: [], lrs: [1.0e-4]}\n")
          .key(),
      "tables.lrs");
  EXPECT_EQ(
      parse_experiment_config(std::string(kMinimal) + "tables: {lrs: [1.0e-5, 1.0e-4]}\n", "x.yaml")
          .tables.lrs,
      (std::vector<double>{1e-5, 1e-4}));
}

TEST(ExperimentConfig, ShippedConfigsLoad) {
  for (const char* name : {"tiny", "demo", "reduced", "v2xsim-seeds", "paper"}) {
    const std::string path = std::string(LDE_SOURCE_DIR) + "/configs/experiments/" + name + ".yaml";
    EXPECT_NO_THROW(load_experiment_config(path)) << path;
  }
}

TEST(ExperimentReport, Base64AndEscaping) {
  EXPECT_EQ(base64(""), "");
  EXPECT_EQ(base64("f"), "Zg==");
  EXPECT_EQ(base64("fo"), "Zm8=");
  EXPECT_EQ(base64("foobar"), "Zm9vYmFy");
  EXPECT_EQ(html_escape("<a & \"b\">"), "&lt;a &amp; &quot;b&quot;&gt;");
}

TEST(ExperimentReport, TablesRenderInBothFormats) {
  Table t;
  t.id = "I";
  t.title = "x";
  t.groups = {{"v2xsim", 2}};
  t.columns = {"Method", "AP@0.3", "AP@0.5"};
  t.rows = {{"lde", "**70.1**", "_60.0_"}};
  const std::string md = to_markdown(t);
  EXPECT_NE(md.find("| v2xsim AP@0.3 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| lde | **70.1** | _60.0_ |"), std::string::npos) << md;
  const std::string html = to_html(t);
  EXPECT_NE(html.find("<th colspan=\"2\">v2xsim</th>"), std::string::npos) << html;
  EXPECT_NE(html.find("<b>70.1</b>"), std::string::npos);
  EXPECT_NE(html.find("<u>60.0</u>"), std::string::npos);
  const std::string svg = svg_line_plot("t", "epoch", "AP", {{"lde", {{1, 50}, {2, 60}}}});
  EXPECT_NE(svg.find("<polyline"), std::string::npos);
  EXPECT_NE(svg.find(">lde<"), std::string::npos);
}

}  // namespace
}  // namespace lde::experiment
