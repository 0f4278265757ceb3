// The options schema in YAML (io/options_yaml.hpp) and as command-line flags
// (apps/lde/options_cli.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "../../apps/lde/options_cli.hpp"  // header-only over CLI11 (a system header)
#include "../common/options_fixture.hpp"
#include "lde/core/error.hpp"
#include "lde/core/options_json.hpp"
#include "lde/io/options_yaml.hpp"

namespace lde::opt_test {
namespace {

std::string yaml_error(const std::string& text) {
  Everything e;
  try {
    opt::from_yaml_text(text, e, "exp.yaml");
  } catch (const ConfigError& err) {
    EXPECT_EQ(err.source(), "exp.yaml");
    return err.key() + " | " + err.what();
  }
  return "";
}

TEST(OptionsYaml, ReadsEveryTypeFromText) {
  Everything e;
  opt::from_yaml_text(R"(
flag: yes
count: 3
big: -9000000000000
seed: 18446744073709551615
budget_ms: .inf
tau: 0.375
gain: 2.5e-1
policy: random
mode: off
range_m: 61.25
batch: ~
parts: [11, 3]
lwh: [4.1, 1.7, 1.3]
names: [x, "true", '12']
filter:
  shrink: false
  eps: {eps_max: 0.9, eps_min: 0.7}
  size: [1.5, 2]
ranges:
  - [0.1, 0.2]
  - [3, 4]
)",
                      e, "exp.yaml");
  EXPECT_TRUE(e.flag);
  EXPECT_EQ(e.count, 3);
  EXPECT_EQ(e.big, -9000000000000);
  EXPECT_EQ(e.seed, 18446744073709551615ull);
  EXPECT_TRUE(std::isinf(e.budget_ms));
  EXPECT_EQ(e.tau, 0.375);
  EXPECT_EQ(e.gain, 0.25f);
  EXPECT_EQ(e.policy, "random");
  EXPECT_EQ(e.mode, Mode::off);  // a name, though YAML 1.1 would call `off` false
  EXPECT_EQ(e.range_m, 61.25);
  EXPECT_FALSE(e.batch.has_value());
  EXPECT_EQ(e.parts, (std::vector<int>{11, 3}));
  EXPECT_EQ(e.lwh[2], 1.3);
  EXPECT_EQ(e.names, (std::vector<std::string>{"x", "true", "12"}));
  EXPECT_FALSE(e.filter.shrink);
  EXPECT_EQ(e.filter.eps.eps_min, 0.7);
  EXPECT_EQ(e.filter.size.hi, 2.0);
  ASSERT_EQ(e.ranges.size(), 2u);
  EXPECT_EQ(e.ranges[1].lo, 3.0);
}

TEST(OptionsYaml, RoundTripThroughToYaml) {
  Everything e;
  e.flag = true;
  e.seed = 42;
  e.budget_ms = std::numeric_limits<double>::infinity();
  e.tau = 0.1;  // 17 digits keep it exact
  e.range_m = 1.0 / 3.0;
  e.policy = "random";
  e.filter.eps = {0.85, 0.8};
  Everything back;
  const std::string y = opt::to_yaml(e);
  opt::from_yaml_text(y, back, "rt.yaml");
  EXPECT_EQ(opt::to_json(back), opt::to_json(e)) << y;
  EXPECT_EQ(opt::to_yaml(back), y);
  EXPECT_NE(y.find("budget_ms: .inf\n"), std::string::npos) << y;
  EXPECT_NE(y.find("parts: [9, 7, 5]\n"), std::string::npos) << y;
  EXPECT_NE(y.find("filter:\n  shrink: true\n  eps:\n    eps_max: 0.84999999999999998\n"),
            std::string::npos)
      << y;
}

TEST(OptionsYaml, ErrorsNameTheKeyPathAndLine) {
  const std::string unknown = yaml_error("count: 3\nfilter:\n  eps:\n    eps_mx: 0.9\n");
  EXPECT_EQ(unknown,
            "filter.eps.eps_mx | exp.yaml: filter.eps.eps_mx: unknown key (known here: eps_max, "
            "eps_min) (line 4)");
  EXPECT_EQ(yaml_error("count: 3\ntau: abc\n"),
            "tau | exp.yaml: tau: must be a number, got 'abc' (line 2)");
  EXPECT_EQ(yaml_error("\n\ncount: 0\n"),
            "count | exp.yaml: count: must be in [1, 10], got 0 (line 3)");
  EXPECT_EQ(yaml_error("parts: [1,\n  2, -4]\n"),
            "parts[2] | exp.yaml: parts[2]: must be >= 1, got -4 (line 2)");
  EXPECT_EQ(yaml_error("tau: .inf\n"), "tau | exp.yaml: tau: must be finite, got inf (line 1)");
  EXPECT_EQ(yaml_error("tau: .nan\n"), "tau | exp.yaml: tau: must be a number, got nan (line 1)");
  EXPECT_EQ(yaml_error("filter: [1, 2]\n"),
            "filter | exp.yaml: filter: must be a map, got a list (line 1)");
  EXPECT_EQ(yaml_error("filter:\n"),
            "filter | exp.yaml: filter: must be a map, got nothing (null) (line 1)");
  EXPECT_EQ(yaml_error("filter:\n  eps:\n    eps_min: 0.99\n"),
            "filter.eps.eps_min | exp.yaml: filter.eps.eps_min: must be <= eps_max (line 3)");
  EXPECT_EQ(yaml_error("count: 2.0\n").substr(0, 8), "count | ");
  EXPECT_EQ(yaml_error("flag: 1\n"),
            "flag | exp.yaml: flag: must be true or false, got '1' (line 1)");
  EXPECT_EQ(yaml_error("? [a]\n: 1\n").substr(0, 4), "? | ");
  EXPECT_EQ(yaml_error("- 1\n- 2\n"),
            "<root> | exp.yaml: <root>: must be a map, got a list (line 1)");
  EXPECT_NE(yaml_error("count: [1\n").find("not valid YAML"), std::string::npos);
  EXPECT_EQ(yaml_error("tau: 0.5\ncount: 2\ntau: 0.25\n"),
            "tau | exp.yaml: tau: repeated key (first on line 1) (line 3)");
  EXPECT_EQ(yaml_error(""), "");  // an empty document: the defaults
}

TEST(OptionsYaml, ReadsUnderAPathPrefix) {
  const YAML::Node root = YAML::Load("labels:\n  eps: {eps_max: 2}\n");
  Filter f;
  try {
    opt::from_yaml(root["labels"], f, "exp.yaml", "labels");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "labels.eps.eps_max");
    EXPECT_NE(std::string(e.what()).find("must be in (0, 1], got 2 (line 2)"), std::string::npos);
  }
}

// ---- CLI ----------------------------------------------------------------------------------

struct Parsed {
  Everything e;
  std::string help;
};

Parsed parse(std::vector<std::string> args) {
  Parsed p;
  CLI::App app("test");
  lde::cli::add_fields(app, p.e, "x");
  p.help = app.help();
  args.insert(args.begin(), "prog");
  std::vector<const char*> argv;
  for (const auto& a : args) argv.push_back(a.c_str());
  app.parse(static_cast<int>(argv.size()), argv.data());
  lde::cli::check_fields(p.e, "x");
  return p;
}

std::string cli_error(std::vector<std::string> args) {
  try {
    (void)parse(std::move(args));
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.source(), "");
    return e.what();
  }
  return "";
}

TEST(OptionsCli, EveryFieldIsAFlag) {
  const Parsed p = parse({"--x-flag",
                          "--x-count",
                          "3",
                          "--x-budget-ms",
                          "inf",
                          "--x-policy",
                          "random",
                          "--x-mode",
                          "fast",
                          "--x-range-m",
                          "12.5",
                          "--x-parts",
                          "4,2",
                          "--x-lwh",
                          "1,2,3",
                          "--no-x-filter-shrink",
                          "--x-filter-eps-eps-min",
                          "0.6",
                          "--x-seed",
                          "18446744073709551615"});
  EXPECT_TRUE(p.e.flag);
  EXPECT_EQ(p.e.count, 3);
  EXPECT_TRUE(std::isinf(p.e.budget_ms));
  EXPECT_EQ(p.e.policy, "random");
  EXPECT_EQ(p.e.mode, Mode::fast);
  EXPECT_EQ(p.e.range_m, 12.5);
  EXPECT_EQ(p.e.parts, (std::vector<int>{4, 2}));
  EXPECT_EQ(p.e.lwh[2], 3.0);
  EXPECT_FALSE(p.e.filter.shrink);
  EXPECT_EQ(p.e.filter.eps.eps_min, 0.6);
  EXPECT_EQ(p.e.seed, 18446744073709551615ull);
  // Nothing given: T{}.
  EXPECT_EQ(opt::to_json(parse({}).e), opt::to_json(Everything{}));
}

TEST(OptionsCli, HelpShowsTheDefaultAndTheBounds) {
  const std::string h = parse({}).help;
  EXPECT_NE(h.find("--x-budget-ms"), std::string::npos) << h;
  EXPECT_NE(h.find("latency budget T in ms, paper §V-A (default: 300; >= 0; inf allowed)"),
            std::string::npos)
      << h;
  EXPECT_NE(h.find("(default: 0.25; in [0, 1))"), std::string::npos) << h;
  EXPECT_NE(h.find("--x-flag,--no-x-flag"), std::string::npos) << h;
  EXPECT_NE(h.find("--x-tau NUMBER"), std::string::npos) << h;
  EXPECT_NE(h.find("--x-count INT"), std::string::npos) << h;
  EXPECT_NE(h.find("--x-parts INT ..."), std::string::npos) << h;
  EXPECT_NE(h.find("mode (default: exact; one of: fast, exact, off)"), std::string::npos) << h;
  EXPECT_NE(h.find("(default: greedy; one of: greedy, random)"), std::string::npos) << h;
  EXPECT_NE(h.find("--x-filter-eps-eps-max"), std::string::npos) << h;
  EXPECT_NE(h.find("(default: [9, 7, 5]; >= 1; at least 1 values)"), std::string::npos) << h;
}

TEST(OptionsCli, BadValuesNameTheFlag) {
  EXPECT_EQ(cli_error({"--x-tau", "1"}), "--x-tau: must be in [0, 1), got 1");
  EXPECT_EQ(cli_error({"--x-tau", "nan"}), "--x-tau: must be a number, got nan");
  EXPECT_EQ(cli_error({"--x-count", "2.5"}), "--x-count: must be an integer, got '2.5'");
  EXPECT_EQ(cli_error({"--x-policy", "best"}),
            "--x-policy: must be one of: greedy, random; got 'best'");
  EXPECT_EQ(cli_error({"--x-parts", "3,0"}), "--x-parts[1]: must be >= 1, got 0");
  EXPECT_EQ(cli_error({"--x-lwh", "1,2"}), "--x-lwh: must have 3 values, got 2");
  EXPECT_EQ(cli_error({"--x-budget-ms", "-1"}), "--x-budget-ms: must be >= 0, got -1");
  // Cross-field checks run after parsing and name the flag too.
  EXPECT_EQ(cli_error({"--x-filter-eps-eps-min", "0.97"}),
            "--x-filter-eps-eps-min: must be <= eps_max");
  EXPECT_EQ(cli_error({"--x-budget-ms", "0"}), "");  // the bound exactly met
}

}  // namespace
}  // namespace lde::opt_test
