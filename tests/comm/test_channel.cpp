#include <gtest/gtest.h>

#include <cmath>

#include "lde/comm/channel.hpp"
#include "lde/core/error.hpp"

namespace lc = lde::comm;

TEST(Channel, DbmToWatt) {
  EXPECT_DOUBLE_EQ(lc::dbm_to_watt(30.0), 1.0);
  EXPECT_DOUBLE_EQ(lc::dbm_to_watt(0.0), 1e-3);
  // −120 dBm = 10^(−150/10) W = 1e-15 W (not 1e-12: dBm is relative to a milliwatt).
  EXPECT_NEAR(lc::dbm_to_watt(-120.0), 1e-15, 1e-15 * 1e-12);
}

TEST(Channel, RateAgainstHandComputedValue) {
  lc::ChannelOptions o;  // B = 20 MHz, p = 5 W, α = 2.3, n0 = −120 dBm
  // d = 50 m, |h|² = 1:
  //   d^α = 50^2.3 = e^(2.3 · ln 50) = e^(2.3 · 3.912023) = e^8.997653 = 8084.0876
  //   SNR = p d^-α |h|² / n0 = 5 / 8084.0876 / 1e-15 = 6.18499e11
  //   log2(1 + SNR) = ln(6.18499e11) / ln 2 = 27.15045 / 0.693147 = 39.16998
  //   R = 20e6 · 39.16998 = 783.3996 Mbit/s
  EXPECT_NEAR(lc::shannon_rate_bps(50.0, 1.0, o), 783.3996e6, 0.001e6);
  // d = 100 m, |h|² = 0.5: SNR = 5 / 39810.717 · 0.5 / 1e-15 = 6.27972e10,
  //   log2 = 35.86998, R = 717.3996 Mbit/s (doubling d costs α·log2(2) = 2.3 bit/s/Hz, the
  //   half fading 1 bit/s/Hz: 39.17 − 3.3 = 35.87).
  EXPECT_NEAR(lc::shannon_rate_bps(100.0, 0.5, o), 717.3996e6, 0.001e6);
  // No fading gain, no rate.
  EXPECT_DOUBLE_EQ(lc::shannon_rate_bps(50.0, 0.0, o), 0.0);
}

TEST(Channel, MinimumDistanceGuard) {
  lc::ChannelOptions o;
  const double at_guard = lc::shannon_rate_bps(1.0, 1.0, o);
  // 1 m: SNR = 5 / 1e-15 = 5e15, log2(5e15 + 1) = 52.15085, R = 1043.017 Mbit/s.
  EXPECT_NEAR(at_guard, 1043.017e6, 0.001e6);
  EXPECT_DOUBLE_EQ(lc::shannon_rate_bps(0.3, 1.0, o), at_guard);
  EXPECT_DOUBLE_EQ(lc::shannon_rate_bps(0.0, 1.0, o), at_guard);
  EXPECT_LT(lc::shannon_rate_bps(1.5, 1.0, o), at_guard);
  o.min_distance_m = 2.0;
  EXPECT_DOUBLE_EQ(lc::shannon_rate_bps(1.0, 1.0, o), lc::shannon_rate_bps(2.0, 1.0, o));
  EXPECT_THROW((void)lc::shannon_rate_bps(std::nan(""), 1.0, o), lde::DataError);
  EXPECT_THROW((void)lc::shannon_rate_bps(10.0, -1.0, o), lde::DataError);
}

TEST(Channel, FadingIsDeterministicAndExponential) {
  const double a = lc::rayleigh_fading_gain(7, 1234, 2);
  EXPECT_EQ(a, lc::rayleigh_fading_gain(7, 1234, 2));  // same seed, frame, agent ⇒ same gain
  EXPECT_NE(a, lc::rayleigh_fading_gain(8, 1234, 2));
  EXPECT_NE(a, lc::rayleigh_fading_gain(7, 1235, 2));
  EXPECT_NE(a, lc::rayleigh_fading_gain(7, 1234, 3));
  // Exp(1): mean 1, median ln 2; 20000 draws give a standard error of 0.007 on the mean.
  const int n = 20000;
  double sum = 0.0;
  int below_median = 0;
  for (int f = 0; f < n; ++f) {
    const double g = lc::rayleigh_fading_gain(42, static_cast<std::uint64_t>(f), 1);
    ASSERT_GT(g, 0.0);
    ASSERT_TRUE(std::isfinite(g));
    sum += g;
    below_median += g < std::log(2.0);
  }
  EXPECT_NEAR(sum / n, 1.0, 0.03);
  EXPECT_NEAR(static_cast<double>(below_median) / n, 0.5, 0.02);
}

TEST(Channel, FrameKey) {
  EXPECT_EQ(lc::frame_key("seq_003", 17), lc::frame_key("seq_003", 17));
  EXPECT_NE(lc::frame_key("seq_003", 17), lc::frame_key("seq_003", 18));
  EXPECT_NE(lc::frame_key("seq_003", 17), lc::frame_key("seq_004", 17));
  lde::core::Frame f;
  f.sequence = "seq_003";
  f.index = 17;
  EXPECT_EQ(lc::frame_key(f), lc::frame_key("seq_003", 17));
}

TEST(Channel, LinksFromPoses) {
  lde::core::Frame f;
  f.sequence = "s";
  f.index = 3;
  f.agents.resize(3);
  f.agents[0].id = 0;
  f.agents[0].T_world_from_sensor.translation() = Eigen::Vector3d(10, 0, 1.9);
  f.agents[1].id = 4;
  f.agents[1].T_world_from_sensor.translation() = Eigen::Vector3d(40, 40, 1.9);  // 50 m away
  f.agents[1].T_world_from_sensor.rotate(Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()));
  f.agents[2].id = 9;
  f.agents[2].T_world_from_sensor.translation() = Eigen::Vector3d(10, -20, 7.9);  // sqrt(436) m

  lc::ChannelOptions o;
  o.rayleigh_fading = false;
  const auto links = lc::frame_links(f, o);
  ASSERT_EQ(links.size(), 2u);
  EXPECT_EQ(links[0].agent_id, 4);
  EXPECT_NEAR(links[0].distance_m, 50.0, 1e-12);
  EXPECT_DOUBLE_EQ(links[0].fading_gain, 1.0);
  EXPECT_NEAR(links[0].rate_bps, 783.3996e6, 0.001e6);
  EXPECT_EQ(links[1].agent_id, 9);
  EXPECT_NEAR(links[1].distance_m, std::sqrt(400.0 + 36.0), 1e-12);
  EXPECT_GT(links[1].rate_bps, links[0].rate_bps);  // closer

  o.rayleigh_fading = true;
  o.seed = 5;
  const auto faded = lc::frame_links(f, o);
  const auto again = lc::frame_links(f, o);
  ASSERT_EQ(faded.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(faded[k].rate_bps, again[k].rate_bps);
    EXPECT_EQ(faded[k].fading_gain,
              lc::rayleigh_fading_gain(5, lc::frame_key(f), faded[k].agent_id));
    EXPECT_DOUBLE_EQ(faded[k].rate_bps,
                     lc::shannon_rate_bps(faded[k].distance_m, faded[k].fading_gain, o));
  }
  f.index = 4;  // another frame: another draw
  EXPECT_NE(lc::frame_links(f, o)[0].fading_gain, faded[0].fading_gain);

  lde::core::Frame alone;
  alone.agents.resize(1);
  EXPECT_TRUE(lc::frame_links(alone, o).empty());
}

TEST(Channel, ValidatesOptions) {
  lc::ChannelOptions o;
  EXPECT_NO_THROW(lc::validate(o));
  o.bandwidth_hz = 0;
  EXPECT_THROW(lc::validate(o), lde::ConfigError);
  o = {};
  o.path_loss_exponent = std::nan("");
  EXPECT_THROW(lc::validate(o), lde::ConfigError);
  o = {};
  o.min_distance_m = 0;
  EXPECT_THROW(lc::validate(o), lde::ConfigError);
}
