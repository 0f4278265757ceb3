// The labels options on the options schema (labels/options.hpp): the field bounds and checks
// reject what validate() rejects; YAML-shaped nesting of the FoV filter's eq. (7) parameters.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <string>

#include "lde/core/error.hpp"
#include "lde/core/options_json.hpp"
#include "lde/labels/options.hpp"

namespace lde::labels {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

template <class O>
void expect_same_verdict(const O& o, const std::string& what) {
  bool schema_ok = true, validate_ok = true;
  try {
    opt::check(o);
  } catch (const ConfigError&) {
    schema_ok = false;
  }
  try {
    validate(o);
  } catch (const ConfigError&) {
    validate_ok = false;
  }
  EXPECT_EQ(schema_ok, validate_ok) << what;
}

TEST(LabelsOptions, FovBoundsAgreeWithValidate) {
  const std::function<void(FovFilterOptions&)> edits[] = {
      [](auto& o) { o.eps.eps_max = 1; },
      [](auto& o) { o.eps.eps_max = 1.0001; },
      [](auto& o) { o.eps.eps_min = 0; },
      [](auto& o) { o.eps.eps_min = 0.95; },
      [](auto& o) { o.eps.eps_min = 0.96; },
      [](auto& o) { o.eps.lambda_per_m = 0; },
      [](auto& o) { o.eps.lambda_per_m = -1; },
      [](auto& o) { o.eps.lambda_per_m = kInf; },
      [](auto& o) { o.voxel_size_m = 0; },
      [](auto& o) { o.voxel_size_m = 1e-3; },
      [](auto& o) { o.own_box_margin_m = 0; },
      [](auto& o) { o.own_box_margin_m = -0.1; },
      [](auto& o) { o.ground_clearance_m = std::nan(""); },
      [](auto& o) { o.beam_gap_deg = 19.99; },
      [](auto& o) { o.beam_gap_deg = 20; },
      [](auto& o) { o.min_overlap_m2 = 0; },
      [](auto& o) { o.min_overlap_m2 = -1e-9; },
  };
  int i = 0;
  for (const auto& edit : edits) {
    FovFilterOptions o;
    edit(o);
    expect_same_verdict(o, "fov edit " + std::to_string(i++));
  }
}

TEST(LabelsOptions, FovJsonNestsEps) {
  FovFilterOptions o;
  opt::from_json(nlohmann::json::parse(R"({"eps": {"eps_max": 0.9}, "los_points": false})"), o,
                 "fov.json", "fov");
  EXPECT_EQ(o.eps.eps_max, 0.9);
  EXPECT_EQ(o.eps.eps_min, 0.8);
  EXPECT_FALSE(o.los_points);
  try {
    opt::from_json(nlohmann::json::parse(R"({"eps": {"eps_min": 0.91}})"), o, "fov.json", "fov");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "fov.eps.eps_min");
  }
  // The sensor is per frame, not an option.
  EXPECT_EQ(opt::schema_of<FovFilterOptions>().find("range_m"), nullptr);
  EXPECT_EQ(opt::schema_of<FovFilterOptions>().find("sensor_origin"), nullptr);
}

}  // namespace
}  // namespace lde::labels
