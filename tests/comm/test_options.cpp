// The sharing and channel options on the options schema (comm/options.hpp): the field bounds
// reject what validate() rejects, and the canonical JSON round-trips, inf budget included.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>

#include "lde/comm/options.hpp"
#include "lde/core/error.hpp"
#include "lde/core/options_json.hpp"

namespace lc = lde::comm;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Both the schema and validate() accept `o`, or both reject it.
template <class O>
void expect_same_verdict(const O& o, const char* what) {
  bool schema_ok = true, validate_ok = true;
  try {
    lde::opt::check(o);
  } catch (const lde::ConfigError&) {
    schema_ok = false;
  }
  try {
    lc::validate(o);
  } catch (const lde::ConfigError&) {
    validate_ok = false;
  }
  EXPECT_EQ(schema_ok, validate_ok) << what;
}

TEST(CommOptions, SharingBoundsAgreeWithValidate) {
  const std::function<void(lc::SharingOptions&)> edits[] = {
      [](auto& o) { o.budget_ms = 0; },
      [](auto& o) { o.budget_ms = kInf; },
      [](auto& o) { o.budget_ms = -1e-9; },
      [](auto& o) { o.budget_ms = std::nan(""); },
      [](auto& o) { o.policy = "where2comm"; },
      [](auto& o) { o.policy = "best"; },
      [](auto& o) { o.cell_h = 1; },
      [](auto& o) { o.cell_w = 0; },
      [](auto& o) { o.cell_h = 65535; },
      [](auto& o) { o.cell_w = 65536; },
      [](auto& o) { o.where2comm_kernel = 1; },
      [](auto& o) { o.where2comm_kernel = 4; },
      [](auto& o) { o.where2comm_kernel = 63; },
      [](auto& o) { o.where2comm_kernel = 65; },
      [](auto& o) { o.where2comm_sigma = 0; },
      [](auto& o) { o.where2comm_sigma = kInf; },
      [](auto& o) { o.where2comm_threshold = 0; },
      [](auto& o) { o.where2comm_threshold = 1; },
  };
  int i = 0;
  for (const auto& edit : edits) {
    lc::SharingOptions o;
    edit(o);
    expect_same_verdict(o, ("sharing edit " + std::to_string(i++)).c_str());
  }
}

TEST(CommOptions, ChannelBoundsAgreeWithValidate) {
  const std::function<void(lc::ChannelOptions&)> edits[] = {
      [](auto& o) { o.bandwidth_hz = 1; },        [](auto& o) { o.bandwidth_hz = 0; },
      [](auto& o) { o.tx_power_w = kInf; },       [](auto& o) { o.path_loss_exponent = -2; },
      [](auto& o) { o.noise_power_dbm = -kInf; }, [](auto& o) { o.noise_power_dbm = -200; },
      [](auto& o) { o.min_distance_m = 0; },      [](auto& o) { o.min_distance_m = 1e-3; },
  };
  int i = 0;
  for (const auto& edit : edits) {
    lc::ChannelOptions o;
    edit(o);
    expect_same_verdict(o, ("channel edit " + std::to_string(i++)).c_str());
  }
}

TEST(CommOptions, CanonicalJsonRoundTrips) {
  lc::SharingOptions o;
  o.budget_ms = kInf;
  o.policy = "random";
  o.dtype = lc::FeatureDtype::fp16;
  o.cell_h = 2;
  o.cell_w = 8;
  o.seed = 12345678901234ULL;
  const auto j = lde::opt::to_json(o);
  EXPECT_EQ(j["budget_ms"], "inf");
  EXPECT_EQ(j["dtype"], "fp16");
  EXPECT_EQ(j.begin().key(), "policy");
  lc::SharingOptions back;
  lde::opt::from_json(nlohmann::json::parse(j.dump()), back, "share.json", "sharing");
  EXPECT_EQ(lde::opt::to_json(back), j);
  EXPECT_TRUE(std::isinf(back.budget_ms));
  try {
    lde::opt::from_json(nlohmann::json::parse(R"({"policy": "best"})"), back, "share.json",
                        "sharing");
    FAIL();
  } catch (const lde::ConfigError& e) {
    EXPECT_EQ(e.key(), "sharing.policy");
  }
  lc::ChannelOptions c;
  c.noise_power_dbm = -97.5;
  c.rayleigh_fading = false;
  lc::ChannelOptions cb;
  lde::opt::from_json(lde::opt::to_json(c), cb, "x");
  EXPECT_EQ(cb.noise_power_dbm, -97.5);
  EXPECT_FALSE(cb.rayleigh_fading);
}

}  // namespace
