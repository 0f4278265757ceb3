// The options schema (core/options.hpp) and its JSON binding (core/options_json.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "../common/options_fixture.hpp"
#include "lde/core/error.hpp"
#include "lde/core/options.hpp"
#include "lde/core/options_json.hpp"

namespace lde::opt_test {
namespace {

using nlohmann::json;

// The error a JSON read throws: "key | message", or "" when it does not throw.
std::string json_error(const std::string& text, const std::string& path = "everything") {
  Everything e;
  try {
    opt::from_json(json::parse(text), e, "cfg.json", path);
  } catch (const ConfigError& err) {
    EXPECT_EQ(err.source(), "cfg.json");
    return err.key() + " | " + err.what();
  }
  return "";
}

std::string key_of(const std::string& error) { return error.substr(0, error.find(" | ")); }

TEST(OptionsSchema, FieldsInDeclarationOrderWithTheirDefaults) {
  const opt::Schema& s = opt::schema_of<Everything>();
  ASSERT_EQ(s.fields.size(), 17u);
  EXPECT_EQ(s.fields[0].key, "flag");
  EXPECT_EQ(s.fields[5].key, "budget_ms");
  EXPECT_TRUE(s.fields[5].bounds.allow_inf);
  EXPECT_EQ(s.fields[6].bounds.describe(), "in [0, 1)");
  EXPECT_EQ(s.fields[1].bounds.describe(), "in [1, 10]");
  EXPECT_EQ(s.fields[8].bounds.describe(), "one of: greedy, random");
  EXPECT_EQ(s.keys().substr(0, 17), "flag, count, big,");
  // The defaults are T{}'s, in field order; an empty optional whose default is empty is left out.
  EXPECT_EQ(opt::to_text(*s.defaults.find("budget_ms")), "300");
  EXPECT_EQ(opt::to_text(*s.defaults.find("lwh")), "[5.065, 1.86, 1.49]");
  EXPECT_EQ(s.defaults.find("range_m"), nullptr);
  EXPECT_EQ(opt::to_text(*s.defaults.find("filter")),
            "{shrink: true, eps: {eps_max: 0.95, eps_min: 0.8}, size: [0.25, 3.75]}");
  EXPECT_NE(s.find("filter")->nested, nullptr);
  EXPECT_EQ(s.find("tau")->nested, nullptr);
}

TEST(OptionsJson, ToJsonIsCanonicalAndOrdered) {
  Everything e;
  e.budget_ms = std::numeric_limits<double>::infinity();
  e.range_m = 80.5;
  e.batch.reset();
  const auto j = opt::to_json(e);
  EXPECT_EQ(j.dump(),
            R"({"flag":false,"count":7,"big":-3,"seed":11,"frames":5,"budget_ms":"inf",)"
            R"("tau":0.25,"gain":1.5,"policy":"greedy","mode":"exact","range_m":80.5,)"
            R"("batch":null,"parts":[9,7,5],"lwh":[5.065,1.86,1.49],"names":["a"],)"
            R"("filter":{"shrink":true,"eps":{"eps_max":0.95,"eps_min":0.8},"size":[0.25,3.75]},)"
            R"("ranges":[[0.0,1.0]]})");
}

TEST(OptionsJson, RoundTripOfAsymmetricValues) {
  Everything e;
  e.flag = true;
  e.count = 3;
  e.big = -9'000'000'000'000;
  e.seed = std::numeric_limits<std::uint64_t>::max();
  e.frames = 49;
  e.budget_ms = std::numeric_limits<double>::infinity();
  e.tau = 0.375;
  e.gain = 0.1f;
  e.policy = "random";
  e.mode = Mode::off;
  e.range_m = 61.25;
  e.batch.reset();
  e.parts = {11, 3};
  e.lwh = {4.1, 1.7, 1.3};
  e.names = {"x", "yz", ""};
  e.filter.shrink = false;
  e.filter.eps = {0.9, 0.7};
  e.filter.size = {1.5, 2.0};
  e.ranges = {{0.1, 0.2}, {3, 4}};
  Everything back;
  opt::from_json(json::parse(opt::to_json(e).dump()), back, "rt.json");
  EXPECT_EQ(opt::to_json(back), opt::to_json(e));
  EXPECT_EQ(back.seed, e.seed);
  EXPECT_EQ(back.big, e.big);
  EXPECT_TRUE(std::isinf(back.budget_ms));
  EXPECT_EQ(back.gain, 0.1f);
  EXPECT_EQ(back.mode, Mode::off);
  EXPECT_FALSE(back.batch.has_value());
  EXPECT_EQ(back.ranges[1].hi, 4.0);
  EXPECT_EQ(opt::write(back), opt::write(e));
}

TEST(OptionsJson, AbsentKeysKeepTheValuesHeld) {
  Everything e;
  e.count = 9;
  e.filter.eps.eps_min = 0.5;
  opt::from_json(json::parse(R"({"tau": 0.5, "filter": {"eps": {"eps_max": 0.75}}})"), e, "x");
  EXPECT_EQ(e.count, 9);
  EXPECT_EQ(e.tau, 0.5);
  EXPECT_EQ(e.filter.eps.eps_max, 0.75);
  EXPECT_EQ(e.filter.eps.eps_min, 0.5);  // only the key present changes
  EXPECT_TRUE(e.filter.shrink);
  opt::from_json(json::object(), e, "x");
  EXPECT_EQ(e.tau, 0.5);
}

TEST(OptionsJson, UnknownKeyListsTheKnownKeys) {
  const std::string e = json_error(R"({"filter": {"eps": {"eps_mx": 0.9}}})");
  EXPECT_EQ(key_of(e), "everything.filter.eps.eps_mx");
  EXPECT_NE(e.find("cfg.json: everything.filter.eps.eps_mx: unknown key (known here: eps_max, "
                   "eps_min)"),
            std::string::npos)
      << e;
  EXPECT_EQ(key_of(json_error(R"({"Tau": 0.1})")), "everything.Tau");
  // Without a path prefix the key stands alone.
  EXPECT_EQ(key_of(json_error(R"({"nope": 1})", "")), "nope");
}

TEST(OptionsJson, WrongTypesNameTheFullPath) {
  EXPECT_EQ(key_of(json_error(R"({"count": 2.5})")), "everything.count");
  EXPECT_NE(json_error(R"({"count": 2.5})").find("must be an integer, got 2.5"), std::string::npos);
  EXPECT_EQ(key_of(json_error(R"({"count": "3"})")), "everything.count");
  EXPECT_EQ(key_of(json_error(R"({"flag": 1})")), "everything.flag");
  EXPECT_EQ(key_of(json_error(R"({"tau": "abc"})")), "everything.tau");
  EXPECT_EQ(key_of(json_error(R"({"tau": null})")), "everything.tau");
  EXPECT_EQ(key_of(json_error(R"({"policy": 3})")), "everything.policy");
  EXPECT_EQ(key_of(json_error(R"({"parts": 3})")), "everything.parts");
  EXPECT_EQ(key_of(json_error(R"({"parts": [1, "x"]})")), "everything.parts[1]");
  EXPECT_EQ(key_of(json_error(R"({"lwh": [1, 2]})")), "everything.lwh");
  EXPECT_NE(json_error(R"({"lwh": [1, 2]})").find("must have 3 values, got 2"), std::string::npos);
  EXPECT_EQ(key_of(json_error(R"({"lwh": [1, 2, -3]})")), "everything.lwh[2]");
  EXPECT_EQ(key_of(json_error(R"({"filter": 3})")), "everything.filter");
  EXPECT_EQ(key_of(json_error(R"({"filter": {"size": [1]}})")), "everything.filter.size");
  EXPECT_NE(json_error(R"({"filter": {"size": [1]}})").find("must be [lo, hi]"), std::string::npos);
  EXPECT_EQ(key_of(json_error(R"({"filter": {"size": [1, "a"]}})")), "everything.filter.size[1]");
  EXPECT_EQ(key_of(json_error(R"({"ranges": [[0, 1], {"lo": 1}]})")), "everything.ranges[1]");
  EXPECT_EQ(key_of(json_error(R"({"mode": "slow"})")), "everything.mode");
  EXPECT_NE(json_error(R"({"mode": "slow"})").find("must be one of: fast, exact, off; got 'slow'"),
            std::string::npos);
  EXPECT_EQ(key_of(json_error(R"([1, 2])")), "everything");
  EXPECT_EQ(key_of(json_error(R"([1, 2])", "")), "<root>");
}

TEST(OptionsJson, BoundEdgesExactlyMetPass) {
  EXPECT_EQ(json_error(R"({"count": 1})"), "");
  EXPECT_EQ(json_error(R"({"count": 10})"), "");
  EXPECT_EQ(key_of(json_error(R"({"count": 0})")), "everything.count");
  EXPECT_NE(json_error(R"({"count": 11})").find("must be in [1, 10], got 11"), std::string::npos);
  EXPECT_EQ(json_error(R"({"tau": 0})"), "");
  EXPECT_EQ(json_error(R"({"tau": 0.9999999})"), "");
  EXPECT_NE(json_error(R"({"tau": 1})").find("must be in [0, 1), got 1"), std::string::npos);
  EXPECT_EQ(json_error(R"({"budget_ms": 0})"), "");
  EXPECT_NE(json_error(R"({"budget_ms": -0.001})").find("must be >= 0, got -0.001"),
            std::string::npos);
  EXPECT_EQ(json_error(R"({"frames": 50})"), "");
  EXPECT_EQ(key_of(json_error(R"({"frames": 51})")), "everything.frames");
  EXPECT_EQ(key_of(json_error(R"({"frames": -1})")), "everything.frames");
  EXPECT_EQ(key_of(json_error(R"({"gain": 0})")), "everything.gain");  // exclusive
  EXPECT_EQ(json_error(R"({"gain": 1e-30})"), "");
  EXPECT_EQ(key_of(json_error(R"({"gain": 1e300})")), "everything.gain");  // beyond float
  EXPECT_EQ(json_error(R"({"parts": [1]})"), "");
  EXPECT_EQ(key_of(json_error(R"({"parts": []})")), "everything.parts");
  EXPECT_EQ(key_of(json_error(R"({"parts": [2, 0]})")), "everything.parts[1]");
  EXPECT_EQ(json_error(R"({"filter": {"eps": {"eps_max": 1, "eps_min": 1}}})"), "");
}

TEST(OptionsJson, IntegerRanges) {
  EXPECT_EQ(key_of(json_error(R"({"count": 3000000000})")), "everything.count");
  EXPECT_EQ(key_of(json_error(R"({"seed": -1})")), "everything.seed");
  EXPECT_EQ(json_error(R"({"seed": 18446744073709551615})"), "");
  EXPECT_EQ(json_error(R"({"big": -9223372036854775808})"), "");
  EXPECT_EQ(key_of(json_error(R"({"big": 9223372036854775808})")), "everything.big");
}

TEST(OptionsJson, InfinityOnlyWhereAllowedAndNeverNan) {
  Everything e;
  opt::from_json(json::parse(R"({"budget_ms": "inf"})"), e, "x");
  EXPECT_TRUE(std::isinf(e.budget_ms) && e.budget_ms > 0);
  // -inf is below the lower bound 0.
  EXPECT_NE(json_error(R"({"budget_ms": "-inf"})").find("must be >= 0, got -inf"),
            std::string::npos);
  EXPECT_NE(json_error(R"({"tau": "inf"})").find("must be finite, got inf"), std::string::npos);
  EXPECT_NE(json_error(R"({"budget_ms": "nan"})").find("must be a number, got nan"),
            std::string::npos);
  // A value built in code is checked the same way.
  Everything n;
  n.tau = std::nan("");
  EXPECT_THROW(opt::check(n), ConfigError);
  n.tau = 0.5;
  n.budget_ms = std::numeric_limits<double>::infinity();
  EXPECT_NO_THROW(opt::check(n));
  n.lwh[1] = std::numeric_limits<double>::infinity();
  try {
    opt::check(n, "", "x");
    FAIL();
  } catch (const ConfigError& err) {
    EXPECT_EQ(err.key(), "x.lwh[1]");
  }
}

TEST(OptionsJson, CrossFieldChecksBlameTheirKey) {
  EXPECT_EQ(key_of(json_error(R"({"filter": {"eps": {"eps_min": 0.96}}})")),
            "everything.filter.eps.eps_min");
  EXPECT_NE(json_error(R"({"filter": {"eps": {"eps_min": 0.96}}})").find("must be <= eps_max"),
            std::string::npos);
  EXPECT_EQ(key_of(json_error(R"({"filter": {"size": [3, 2]}})")), "everything.filter.size.hi");
  Everything e;
  e.filter.eps.eps_max = 0.5;
  EXPECT_THROW(opt::check(e), ConfigError);
}

TEST(OptionsJson, OptionalsClearWithNull) {
  Everything e;
  opt::from_json(json::parse(R"({"range_m": 50, "batch": null})"), e, "x");
  EXPECT_EQ(e.range_m, 50.0);
  EXPECT_FALSE(e.batch.has_value());
  EXPECT_EQ(key_of(json_error(R"({"range_m": 0})")), "everything.range_m");  // bound of the value
}

TEST(OptionsJson, DataErrorsForDataFiles) {
  Everything e;
  try {
    opt::from_json(json::parse(R"({"count": 0})"), e, "labels.json", "provenance",
                   opt::ErrorKind::data);
    FAIL();
  } catch (const DataError& err) {
    EXPECT_EQ(err.path(), "labels.json");
    EXPECT_EQ(err.field(), "provenance.count");
  }
}

TEST(OptionsJson, OrderedJsonInputToo) {
  Everything e;
  opt::from_json(nlohmann::ordered_json::parse(R"({"count": 2})"), e, "x");
  EXPECT_EQ(e.count, 2);
}

TEST(OptionsText, ScalarsFromTextAsYamlAndFlagsGiveThem) {
  const opt::Where w{"src", "k", opt::ErrorKind::config};
  const opt::Bounds none;
  opt::Bounds inf;
  inf.allow_inf = true;
  EXPECT_EQ(opt::detail::read_real(opt::Value::text("1e-4"), none, w), 1e-4);
  EXPECT_EQ(opt::detail::read_real(opt::Value::text("+2.5"), none, w), 2.5);
  EXPECT_EQ(opt::detail::read_real(opt::Value::text("-3"), none, w), -3.0);
  EXPECT_TRUE(std::isinf(opt::detail::read_real(opt::Value::text(".inf"), inf, w)));
  EXPECT_TRUE(std::isinf(opt::detail::read_real(opt::Value::text("Infinity"), inf, w)));
  EXPECT_LT(opt::detail::read_real(opt::Value::text("-.inf"), inf, w), 0);
  EXPECT_THROW((void)opt::detail::read_real(opt::Value::text(".nan"), inf, w), ConfigError);
  EXPECT_THROW((void)opt::detail::read_real(opt::Value::text("1.5x"), none, w), ConfigError);
  EXPECT_THROW((void)opt::detail::read_real(opt::Value::text(""), none, w), ConfigError);
  EXPECT_THROW((void)opt::detail::read_real(opt::Value::text("--1"), none, w), ConfigError);
  EXPECT_EQ(opt::detail::read_int(opt::Value::text("-12"), none, w, -100, 100), -12);
  EXPECT_THROW((void)opt::detail::read_int(opt::Value::text("1.0"), none, w, -100, 100),
               ConfigError);
  EXPECT_THROW((void)opt::detail::read_int(opt::Value::text("101"), none, w, -100, 100),
               ConfigError);
  EXPECT_THROW((void)opt::detail::read_uint(opt::Value::text("-1"), none, w, 100), ConfigError);
  EXPECT_TRUE(opt::detail::read_bool(opt::Value::text("True"), w));
  EXPECT_FALSE(opt::detail::read_bool(opt::Value::text("off"), w));
  EXPECT_THROW((void)opt::detail::read_bool(opt::Value::text("1"), w), ConfigError);
  try {
    (void)opt::detail::read_real(opt::Value::text("abc", 12), none, w);
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()), "src: k: must be a number, got 'abc' (line 12)");
  }
}

}  // namespace
}  // namespace lde::opt_test

namespace lde::opt_test {
namespace {

// A struct that holds another's fields at its own level, as a member and as a base (the
// experiment config's `adapt:` map: adapt::AdaptOptions' keys beside its own test_limit).
struct WithEps {
  Eps eps;
  int own = 3;
};
inline void describe(opt::Fields<WithEps>& f) {
  f.flatten(&WithEps::eps);
  f("own", &WithEps::own, "a key of its own").ge(0);
}
struct FromEps : Eps {
  int own = 4;
};
inline void describe(opt::Fields<FromEps>& f) {
  f.flatten_base<Eps>();
  f("own", &FromEps::own, "a key of its own");
}

TEST(OptionsFlatten, TheInnerKeysReadAndWriteAtTheOuterLevelWithTheirBoundsAndChecks) {
  WithEps w;
  opt::from_json(json::parse(R"({"eps_max": 0.9, "own": 7})"), w, "w.json");
  EXPECT_DOUBLE_EQ(w.eps.eps_max, 0.9);
  EXPECT_EQ(w.own, 7);
  EXPECT_EQ(
      opt::to_json(w).dump(),
      opt::to_json(w.eps).dump().substr(0, opt::to_json(w.eps).dump().size() - 1) + ",\"own\":7}");
  FromEps b;
  opt::from_json(json::parse(R"({"eps_min": 0.7, "own": 1})"), b, "b.json");
  EXPECT_DOUBLE_EQ(b.eps_min, 0.7);
  EXPECT_EQ(b.own, 1);
  // The inner struct's cross-field check still runs, blaming its key at the outer level.
  try {
    opt::from_json(json::parse(R"({"eps_max": 0.5, "eps_min": 0.6})"), b, "b.json", "adapt");
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "adapt.eps_min") << e.what();
  }
  EXPECT_THROW(opt::from_json(json::parse(R"({"eps": {"eps_max": 0.9}})"), w, "w.json"),
               ConfigError);  // no sub-map
}

}  // namespace
}  // namespace lde::opt_test
