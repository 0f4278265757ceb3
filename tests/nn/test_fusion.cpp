#include <gtest/gtest.h>

#include <limits>

#include "lde/core/error.hpp"
#include "lde/nn/fusion.hpp"

namespace {

using lde::nn::AttentionFusion;
using lde::nn::FusionOptions;

constexpr std::int64_t kC = 16, kH = 6, kW = 7;

/// A fusion whose output layers are not zero (so attention has a visible effect).
AttentionFusion trained_like_fusion(FusionOptions o = {}) {
  torch::manual_seed(7);
  o.heads = 4;
  o.zero_init_residual = false;
  AttentionFusion f(kC, o);
  f->eval();
  return f;
}

torch::Tensor features(std::int64_t n, std::uint64_t seed) {
  torch::manual_seed(seed);
  return torch::randn({n, kC, kH, kW});
}

float max_diff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<float>();
}

TEST(Fusion, FreshFusionIsTheIdentityOnTheLearner) {
  AttentionFusion f(kC, FusionOptions{.heads = 4});
  const auto x = features(3, 1);
  const auto present = torch::ones({3, kH, kW}, torch::kBool);
  const auto y = f->forward(x, present);
  ASSERT_EQ(y.sizes(), (std::vector<std::int64_t>{1, kC, kH, kW}));
  EXPECT_EQ(max_diff(y[0], x[0]), 0.0f);
}

TEST(Fusion, LearnerAloneEqualsTheSingleAgentPath) {
  auto f = trained_like_fusion();
  const auto x = features(3, 2);
  const auto nobody = torch::zeros({3, kH, kW}, torch::kBool);
  const auto y = f->forward(x, nobody);
  const auto s = f->single(x.slice(0, 0, 1));
  EXPECT_LT(max_diff(y, s), 1e-5f);
  // ...and a single map equals forward() with N = 1.
  const auto y1 = f->forward(x.slice(0, 0, 1), torch::ones({1, kH, kW}, torch::kBool));
  EXPECT_LT(max_diff(y1, s), 1e-5f);
  // The single path is not the identity for a non-trivial fusion (the test could not pass by
  // accident with an identity block).
  EXPECT_GT(max_diff(s, x.slice(0, 0, 1)), 1e-2f);
}

TEST(Fusion, MaskedAgentFeaturesHaveNoEffect) {
  auto f = trained_like_fusion();
  auto x = features(3, 3);
  auto present = torch::ones({3, kH, kW}, torch::kBool);
  present[2].fill_(false);
  present[1].slice(0, 0, 3).fill_(false);  // agent 1 only in rows 3..5
  const auto y = f->forward(x, present);
  // Anything at all in the masked places: huge values, NaN, Inf.
  auto x2 = x.clone();
  x2[2].fill_(std::numeric_limits<float>::quiet_NaN());
  x2[1].slice(1, 0, 3).fill_(1e30f);
  x2[1][0][0][0] = std::numeric_limits<float>::infinity();
  const auto y2 = f->forward(x2, present);
  EXPECT_FALSE(torch::isnan(y2).any().item<bool>());
  EXPECT_EQ(max_diff(y, y2), 0.0f);
  // Equal to leaving agent 2 out entirely.
  const auto y3 = f->forward(x.slice(0, 0, 2), present.slice(0, 0, 2));
  EXPECT_LT(max_diff(y, y3), 1e-5f);
}

TEST(Fusion, PresentAgentsChangeTheOutputOnlyWhereTheyArePresent) {
  auto f = trained_like_fusion();
  const auto x = features(2, 4);
  auto present = torch::zeros({2, kH, kW}, torch::kBool);
  present[1].slice(1, 4, kW).fill_(true);  // columns 4..6 only
  const auto y = f->forward(x, present);
  const auto s = f->single(x.slice(0, 0, 1));
  EXPECT_LT(max_diff(y.slice(3, 0, 4), s.slice(3, 0, 4)), 1e-5f);
  EXPECT_GT(max_diff(y.slice(3, 4, kW), s.slice(3, 4, kW)), 1e-3f);
}

TEST(Fusion, SkippingLearnerOnlyLocationsIsExact) {
  const auto x = features(4, 5);
  auto present = torch::rand({4, kH, kW}) > 0.6;  // a patchwork, many learner-only cells
  auto skip = trained_like_fusion(FusionOptions{.skip_single_locations = true});
  auto dense = trained_like_fusion(FusionOptions{.skip_single_locations = false});
  const auto a = skip->forward(x, present);
  const auto b = dense->forward(x, present);
  EXPECT_LT(max_diff(a, b), 1e-5f);
}

TEST(Fusion, OtherAgentsOrderDoesNotMatter) {
  auto f = trained_like_fusion();
  const auto x = features(3, 6);
  auto present = torch::rand({3, kH, kW}) > 0.3;
  const auto y = f->forward(x, present);
  const auto perm = torch::tensor({0, 2, 1}, torch::kLong);
  const auto yp = f->forward(x.index_select(0, perm), present.index_select(0, perm));
  EXPECT_LT(max_diff(y, yp), 1e-5f);
  // but the learner is special: swapping it with another agent changes the result
  const auto swap = torch::tensor({1, 0, 2}, torch::kLong);
  const auto all = torch::ones({3, kH, kW}, torch::kBool);
  EXPECT_GT(max_diff(f->forward(x, all), f->forward(x.index_select(0, swap), all)), 1e-3f);
}

TEST(Fusion, GradientsReachPresentFeaturesAndNotAbsentOnes) {
  auto f = trained_like_fusion();
  f->train();
  auto x = features(3, 8).requires_grad_(true);
  auto present = torch::ones({3, kH, kW}, torch::kBool);
  present[2].fill_(false);
  f->forward(x, present).pow(2).sum().backward();
  ASSERT_TRUE(x.grad().defined());
  EXPECT_GT(x.grad()[0].abs().sum().item<float>(), 0.0f);
  EXPECT_GT(x.grad()[1].abs().sum().item<float>(), 0.0f);
  EXPECT_EQ(x.grad()[2].abs().sum().item<float>(), 0.0f);
  for (const auto& p : f->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<float>(), 0.0f) << p.key();
  }
}

TEST(Fusion, BadOptionsAndShapesAreRejected) {
  EXPECT_THROW(AttentionFusion(kC, FusionOptions{.heads = 3}), lde::ConfigError);
  EXPECT_THROW(AttentionFusion(kC, FusionOptions{.heads = 0}), lde::ConfigError);
  EXPECT_THROW(AttentionFusion(kC, FusionOptions{.heads = 4, .ffn_ratio = 0}), lde::ConfigError);
  AttentionFusion f(kC, FusionOptions{.heads = 4});
  const auto x = features(2, 9);
  EXPECT_THROW(f->forward(x, torch::ones({3, kH, kW}, torch::kBool)), c10::Error);
  EXPECT_THROW(f->forward(x, torch::ones({2, kH, kW}, torch::kFloat32)), c10::Error);
  EXPECT_THROW(f->forward(torch::zeros({2, kC + 1, kH, kW}), torch::ones({2, kH, kW}, torch::kBool)),
               c10::Error);
}

}  // namespace
