#include <gtest/gtest.h>

#include "lde/core/error.hpp"
#include "lde/nn/tensor.hpp"

namespace {

TEST(Tensor, CloudViewSharesMemoryAndShape) {
  lde::core::PointCloud cloud;
  cloud.push_back(1.f, 2.f, 3.f, 0.5f);
  cloud.push_back(-4.f, 5.5f, -6.f, 0.25f);
  const torch::Tensor t = lde::nn::as_tensor(cloud);
  ASSERT_EQ(t.dim(), 2);
  EXPECT_EQ(t.size(0), 2);
  EXPECT_EQ(t.size(1), 4);
  EXPECT_EQ(t.data_ptr<float>(), cloud.data());  // no copy
  EXPECT_FLOAT_EQ(t[1][1].item<float>(), 5.5f);
  EXPECT_FLOAT_EQ(t.sum().item<float>(), 1 + 2 + 3 + 0.5f - 4 + 5.5f - 6 + 0.25f);
}

TEST(Tensor, AutogradThroughLinearLayer) {
  // Proves the LibTorch toolchain end to end: module, forward, backward, optimiser step.
  torch::manual_seed(0);
  torch::nn::Linear lin(3, 1);
  torch::optim::SGD opt(lin->parameters(), /*lr=*/0.02);
  const auto x = torch::tensor({{1.f, 2.f, 3.f}});
  const auto target = torch::tensor({{1.f}});
  const float before = torch::mse_loss(lin(x), target).item<float>();
  for (int i = 0; i < 20; ++i) {
    opt.zero_grad();
    auto loss = torch::mse_loss(lin(x), target);
    loss.backward();
    opt.step();
  }
  const float after = torch::mse_loss(lin(x), target).item<float>();
  EXPECT_LT(after, 0.01f * before + 1e-6f);
}

TEST(Tensor, DeviceParsing) {
  EXPECT_TRUE(lde::nn::parse_device("cpu").is_cpu());
  EXPECT_THROW(lde::nn::parse_device("gpu0"), lde::UsageError);
}

TEST(Tensor, ThreadsFromHardware) {
  EXPECT_GE(lde::nn::set_torch_threads(0), 1);
  EXPECT_EQ(lde::nn::set_torch_threads(1), 1);
  EXPECT_THROW(lde::nn::set_torch_threads(-1), lde::UsageError);
}

}  // namespace
