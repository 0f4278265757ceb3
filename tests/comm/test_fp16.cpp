#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "lde/comm/fp16.hpp"

namespace lc = lde::comm;

TEST(Fp16, KnownValues) {
  EXPECT_EQ(lc::float_to_half_bits(0.0f), 0x0000);
  EXPECT_EQ(lc::float_to_half_bits(-0.0f), 0x8000);
  EXPECT_EQ(lc::float_to_half_bits(1.0f), 0x3c00);
  EXPECT_EQ(lc::float_to_half_bits(-2.0f), 0xc000);
  EXPECT_EQ(lc::float_to_half_bits(0.333251953125f), 0x3555);
  EXPECT_EQ(lc::float_to_half_bits(65504.0f), 0x7bff);  // largest finite
  EXPECT_EQ(lc::float_to_half_bits(65519.0f), 0x7bff);  // rounds down
  EXPECT_EQ(lc::float_to_half_bits(65520.0f), 0x7c00);  // tie rounds to even = Inf
  EXPECT_EQ(lc::float_to_half_bits(INFINITY), 0x7c00);
  EXPECT_EQ(lc::float_to_half_bits(-INFINITY), 0xfc00);
  EXPECT_EQ(lc::float_to_half_bits(std::ldexp(1.0f, -14)), 0x0400);  // smallest normal
  EXPECT_EQ(lc::float_to_half_bits(std::ldexp(1.0f, -24)), 0x0001);  // smallest subnormal
  EXPECT_EQ(lc::float_to_half_bits(std::ldexp(1.0f, -25)), 0x0000);  // tie: to even (0)
  EXPECT_EQ(lc::float_to_half_bits(std::ldexp(3.0f, -25)), 0x0002);  // 1.5 ulp: tie to even (2)
  EXPECT_EQ(lc::float_to_half_bits(std::ldexp(1.0f, -26)), 0x0000);
  EXPECT_EQ(lc::float_to_half_bits(1.0f + std::ldexp(1.0f, -11)), 0x3c00);  // tie: even
  EXPECT_EQ(lc::float_to_half_bits(1.0f + std::ldexp(3.0f, -11)), 0x3c02);  // tie: even (up)
  EXPECT_EQ(lc::float_to_half_bits(1.0f + std::ldexp(1.0f, -11) + std::ldexp(1.0f, -20)), 0x3c01);
  const std::uint16_t nan = lc::float_to_half_bits(std::nanf(""));
  EXPECT_EQ(nan & 0x7c00, 0x7c00);
  EXPECT_NE(nan & 0x03ff, 0);  // NaN stays NaN, not Inf
  EXPECT_TRUE(std::isnan(lc::half_bits_to_float(nan)));
  EXPECT_EQ(lc::half_bits_to_float(0x0001), std::ldexp(1.0f, -24));
  EXPECT_EQ(lc::half_bits_to_float(0x03ff), std::ldexp(1023.0f, -24));
  EXPECT_EQ(lc::half_bits_to_float(0xfbff), -65504.0f);
}

TEST(Fp16, EveryHalfSurvivesTheRoundTrip) {
  for (std::uint32_t b = 0; b <= 0xffff; ++b) {
    const auto h = static_cast<std::uint16_t>(b);
    const float f = lc::half_bits_to_float(h);
    if (std::isnan(f)) {
      EXPECT_EQ(h & 0x7c00, 0x7c00);
      EXPECT_TRUE(std::isnan(lc::half_bits_to_float(lc::float_to_half_bits(f))));
    } else {
      ASSERT_EQ(lc::float_to_half_bits(f), h) << std::hex << b;
    }
  }
}

TEST(Fp16, RoundingErrorIsHalfAnUlp) {
  std::mt19937 gen(11);
  std::uniform_real_distribution<float> mag(-20.0f, 15.9f);
  std::vector<float> in(100000), back(in.size());
  std::vector<std::uint16_t> h(in.size());
  for (auto& v : in) v = (gen() & 1 ? 1.0f : -1.0f) * std::exp2(mag(gen));
  lc::floats_to_halves(in, h);
  lc::halves_to_floats(h, back);
  for (std::size_t k = 0; k < in.size(); ++k) {
    // Normal range: relative error ≤ 2^-11; subnormal range: absolute error ≤ 2^-25.
    const double bound = std::max(std::ldexp(std::fabs(double(in[k])), -11), std::ldexp(1.0, -25));
    ASSERT_LE(std::fabs(double(back[k]) - double(in[k])), bound) << in[k];
  }
}
