#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "lde/core/box.hpp"
#include "lde/core/error.hpp"
#include "lde/nn/projection.hpp"

namespace {

using lde::nn::BevGrid;

BevGrid make_grid(double x_min, double y_min, double res, int H, int W) {
  BevGrid g;
  g.range = lde::core::BevRange{x_min, x_min + W * res, y_min, y_min + H * res};
  g.res_m = res;
  g.H = H;
  g.W = W;
  return g;
}

BevGrid square_grid() { return make_grid(-4.0, -4.0, 0.5, 16, 16); }  // [-4, 4)², 0.5 m

/// Non-square, off-centre (like DAIR's 504×200): 10 rows × 14 columns of 0.4 m.
BevGrid wide_grid() { return make_grid(-3.0, -2.5, 0.4, 10, 14); }

Eigen::Vector2d cell_center(const BevGrid& g, std::int64_t j, std::int64_t k) {
  return {g.cell_center_x(static_cast<int>(k)), g.cell_center_y(static_cast<int>(j))};
}

/// Values that differ everywhere and in every channel (no symmetry can hide a flipped axis).
torch::Tensor ramp(std::int64_t c, std::int64_t h, std::int64_t w) {
  return torch::arange(c * h * w, torch::kFloat32).reshape({1, c, h, w}).mul(0.37f).add(1.0f).sin().add(
      torch::arange(c * h * w, torch::kFloat32).reshape({1, c, h, w}).mul(0.01f));
}

Eigen::Isometry3d pose2d(double x, double y, double yaw) {
  return lde::core::make_pose(x, y, 0.0, 0.0, 0.0, yaw);
}

/// Straightforward reference: for every learner cell centre, the agent-frame point, then
/// bilinear interpolation between the agent's cell centres with zeros beyond the border cells
/// (grid_sample's zero padding), and zero where the point falls outside the agent's grid.
torch::Tensor reference_warp(const torch::Tensor& map, const Eigen::Isometry3d& T_learner_from_agent,
                             const BevGrid& g) {
  const auto T_agent_from_learner = T_learner_from_agent.inverse();
  const auto C = map.size(1);
  auto out = torch::zeros_like(map);
  auto in_a = map.accessor<float, 4>();
  auto out_a = out.accessor<float, 4>();
  auto at = [&](std::int64_t c, std::int64_t j, std::int64_t k) -> double {
    if (j < 0 || j >= g.H || k < 0 || k >= g.W) return 0.0;
    return in_a[0][c][j][k];
  };
  for (std::int64_t j = 0; j < g.H; ++j) {
    for (std::int64_t k = 0; k < g.W; ++k) {
      const Eigen::Vector2d pL = cell_center(g, j, k);
      const Eigen::Vector3d pA = T_agent_from_learner * Eigen::Vector3d(pL.x(), pL.y(), 0.0);
      // Outside the agent's grid (beyond its outer edge, not only beyond the border cell
      // centres) the projection is zero, by definition of the validity mask.
      const double x_max = g.range.x_min + g.W * g.res_m, y_max = g.range.y_min + g.H * g.res_m;
      if (pA.x() < g.range.x_min || pA.x() > x_max || pA.y() < g.range.y_min || pA.y() > y_max) {
        continue;
      }
      // continuous cell index: centre of cell k at kk = k
      const double kk = (pA.x() - g.range.x_min) / g.res_m - 0.5;
      const double jj = (pA.y() - g.range.y_min) / g.res_m - 0.5;
      const auto k0 = static_cast<std::int64_t>(std::floor(kk));
      const auto j0 = static_cast<std::int64_t>(std::floor(jj));
      const double fk = kk - k0, fj = jj - j0;
      for (std::int64_t c = 0; c < C; ++c) {
        const double v = (1 - fj) * ((1 - fk) * at(c, j0, k0) + fk * at(c, j0, k0 + 1)) +
                         fj * ((1 - fk) * at(c, j0 + 1, k0) + fk * at(c, j0 + 1, k0 + 1));
        out_a[0][c][j][k] = static_cast<float>(v);
      }
    }
  }
  return out;
}

TEST(Projection, RelativePoseComposesWorldPoses) {
  const auto T_wl = pose2d(10.0, -3.0, 0.4);
  const auto T_wa = pose2d(14.0, 2.0, -1.1);
  const auto T_la = lde::nn::relative_pose(T_wl, T_wa);
  // A point 1 m ahead of the agent, seen from the learner, equals the world point mapped back.
  const Eigen::Vector3d p_agent(1.0, 0.0, 0.0);
  const Eigen::Vector3d expected = T_wl.inverse() * (T_wa * p_agent);
  EXPECT_LT((T_la * p_agent - expected).norm(), 1e-12);
  EXPECT_NEAR(lde::core::yaw_of(T_la), -1.5, 1e-12);
}

TEST(Projection, IdentityPoseLeavesFeaturesUnchanged) {
  for (const auto& g : {square_grid(), wide_grid()}) {
    const auto x = ramp(3, g.H, g.W);
    const std::vector<Eigen::Isometry3d> poses{Eigen::Isometry3d::Identity()};
    const auto p = lde::nn::project_to_learner(x, poses, g);
    ASSERT_EQ(p.values.sizes(), x.sizes());
    EXPECT_LT((p.values - x).abs().max().item<float>(), 1e-5f);
    EXPECT_TRUE(p.valid.all().item<bool>());
  }
}

TEST(Projection, TranslationMovesByWholeCellsWithTheRightSign) {
  const auto g = wide_grid();
  const auto x = ramp(2, g.H, g.W);
  // Agent 3 cells ahead (+x) and 2 cells to the right (−y) of the learner.
  const double dx = 3 * g.res_m, dy = -2 * g.res_m;
  const std::vector<Eigen::Isometry3d> poses{pose2d(dx, dy, 0.0)};
  const auto p = lde::nn::project_to_learner(x, poses, g);
  // What the agent has at its cell (j, k) the learner finds at (j − 2, k + 3).
  for (std::int64_t j = 0; j < g.H; ++j) {
    for (std::int64_t k = 0; k < g.W; ++k) {
      const std::int64_t jl = j - 2, kl = k + 3;
      if (jl < 0 || kl >= g.W) continue;
      for (int c = 0; c < 2; ++c) {
        EXPECT_NEAR(p.values[0][c][jl][kl].item<float>(), x[0][c][j][k].item<float>(), 1e-5f)
            << "agent cell " << j << "," << k;
      }
    }
  }
  // Learner cells the agent's grid does not cover are zero and invalid: the last 2 rows (the
  // agent's grid ends 2 rows lower) and the first 3 columns.
  for (std::int64_t j = 0; j < g.H; ++j) {
    for (std::int64_t k = 0; k < g.W; ++k) {
      const bool covered = j < g.H - 2 && k >= 3;
      EXPECT_EQ(p.valid[0][j][k].item<bool>(), covered) << j << "," << k;
      if (!covered) {
        EXPECT_EQ(p.values[0][0][j][k].item<float>(), 0.0f);
      }
    }
  }
}

TEST(Projection, HalfCellTranslationInterpolatesBilinearly) {
  const auto g = square_grid();
  const auto x = ramp(1, g.H, g.W);
  const std::vector<Eigen::Isometry3d> poses{pose2d(0.5 * g.res_m, 0.0, 0.0)};
  const auto p = lde::nn::project_to_learner(x, poses, g);
  // The learner's cell k+1 centre is half-way between the agent's cells k and k+1.
  const float expected = 0.5f * (x[0][0][5][7].item<float>() + x[0][0][5][8].item<float>());
  EXPECT_NEAR(p.values[0][0][5][8].item<float>(), expected, 1e-5f);
}

TEST(Projection, QuarterTurnRotatesTheMap) {
  const auto g = square_grid();
  const auto x = ramp(2, g.H, g.W);
  // Agent at the learner's position, turned +90°: the agent's +x is the learner's +y.
  const std::vector<Eigen::Isometry3d> poses{pose2d(0.0, 0.0, std::numbers::pi / 2)};
  const auto p = lde::nn::project_to_learner(x, poses, g);
  // agent point (x, y) -> learner (−y, x): agent cell (j, k) lands on learner (k, W−1−j).
  const auto W = g.W;
  for (std::int64_t j = 0; j < g.H; ++j) {
    for (std::int64_t k = 0; k < g.W; ++k) {
      EXPECT_NEAR(p.values[0][1][k][W - 1 - j].item<float>(), x[0][1][j][k].item<float>(), 1e-4f);
    }
  }
  // The same thing said with torch: rotating the array by 90° counter-clockwise in (x, y).
  const auto expected = torch::rot90(x, /*k=*/1, /*dims=*/{3, 2});
  EXPECT_LT((p.values - expected).abs().max().item<float>(), 1e-4f);
  EXPECT_TRUE(p.valid.all().item<bool>());
}

TEST(Projection, GeneralPoseOnNonSquareGridMatchesReference) {
  const auto g = wide_grid();
  const auto x = ramp(3, g.H, g.W);
  const auto T_wl = pose2d(100.0, 50.0, 2.9);
  const auto T_wa = pose2d(101.3, 49.2, 2.9 + 0.37);
  const auto T_la = lde::nn::relative_pose(T_wl, T_wa);
  const std::vector<Eigen::Isometry3d> poses{T_la};
  const auto p = lde::nn::project_to_learner(x, poses, g);
  const auto ref = reference_warp(x, T_la, g);
  EXPECT_LT((p.values - ref).abs().max().item<float>(), 1e-4f);
  // Some cells are covered and some not, and the mask agrees with the reference geometry.
  const auto T_al = T_la.inverse();
  int n_valid = 0;
  for (std::int64_t j = 0; j < g.H; ++j) {
    for (std::int64_t k = 0; k < g.W; ++k) {
      const auto pl = cell_center(g, j, k);
      const Eigen::Vector3d pa = T_al * Eigen::Vector3d(pl.x(), pl.y(), 0.0);
      const bool inside = pa.x() >= g.range.x_min && pa.x() <= g.range.x_max &&
                          pa.y() >= g.range.y_min && pa.y() <= g.range.y_max;
      EXPECT_EQ(p.valid[0][j][k].item<bool>(), inside) << j << "," << k;
      n_valid += inside;
    }
  }
  EXPECT_GT(n_valid, 0);
  EXPECT_LT(n_valid, g.H * g.W);
}

TEST(Projection, BatchOfAgentsWarpsEachByItsOwnPose) {
  const auto g = square_grid();
  const auto x = torch::cat({ramp(2, g.H, g.W), ramp(2, g.H, g.W).flip(3)});
  const std::vector<Eigen::Isometry3d> poses{Eigen::Isometry3d::Identity(), pose2d(1.0, -0.5, 0.2)};
  const auto p = lde::nn::project_to_learner(x, poses, g);
  ASSERT_EQ(p.values.size(0), 2);
  const std::vector<Eigen::Isometry3d> second{poses[1]};
  const auto alone = lde::nn::project_to_learner(x.slice(0, 1, 2), second, g);
  EXPECT_LT((p.values[1] - alone.values[0]).abs().max().item<float>(), 1e-6f);
  EXPECT_LT((p.values[0] - x[0]).abs().max().item<float>(), 1e-5f);
}

TEST(Projection, FarAwayAgentCoversNothing) {
  const auto g = square_grid();
  const auto x = ramp(1, g.H, g.W);
  const std::vector<Eigen::Isometry3d> poses{pose2d(50.0, 0.0, 0.0)};
  const auto p = lde::nn::project_to_learner(x, poses, g);
  EXPECT_FALSE(p.valid.any().item<bool>());
  EXPECT_EQ(p.values.abs().max().item<float>(), 0.0f);
}

TEST(Projection, GradientsFlowBackToTheAgentMap) {
  const auto g = square_grid();
  auto x = ramp(2, g.H, g.W).requires_grad_(true);
  const std::vector<Eigen::Isometry3d> poses{pose2d(0.3, 0.7, 0.5)};
  const auto p = lde::nn::project_to_learner(x, poses, g);
  p.values.sum().backward();
  ASSERT_TRUE(x.grad().defined());
  EXPECT_GT(x.grad().abs().sum().item<float>(), 0.0f);
}

TEST(Projection, CpuTapsEqualGridSampleInValuesAndGradients) {
  // The CPU path (bilinear taps on channels-last maps) against affine_grid + grid_sample, the
  // path other devices take: values within float rounding, the same zeros outside, the same
  // gradient with respect to the maps, on three agents with general poses and channels-last input.
  const auto g = wide_grid();
  const auto x0 =
      torch::cat({ramp(5, g.H, g.W), ramp(5, g.H, g.W).flip(2), ramp(5, g.H, g.W).flip(3)});
  const std::vector<Eigen::Isometry3d> poses{pose2d(0.3, 0.7, 0.5), pose2d(-1.1, 0.2, -2.0),
                                             pose2d(2.5, -0.4, 3.0)};
  auto x = x0.contiguous(torch::MemoryFormat::ChannelsLast).requires_grad_(true);
  const auto p = lde::nn::project_to_learner(x, poses, g);
  EXPECT_TRUE(p.values.is_contiguous(torch::MemoryFormat::ChannelsLast));
  auto xr = x0.clone().requires_grad_(true);
  std::vector<torch::Tensor> thetas;
  for (const auto& T : poses) thetas.push_back(lde::nn::bev_warp_theta(g, T));
  const auto sampling =
      torch::nn::functional::affine_grid(torch::stack(thetas), {3, 5, g.H, g.W}, false);
  namespace F = torch::nn::functional;
  const auto ref = F::grid_sample(xr, sampling.to(torch::kFloat32),
                                  F::GridSampleFuncOptions()
                                      .mode(torch::kBilinear)
                                      .padding_mode(torch::kZeros)
                                      .align_corners(false)) *
                   p.valid.unsqueeze(1).to(torch::kFloat32);
  EXPECT_GT(ref.abs().max().item<float>(), 0.5f);
  EXPECT_LT((p.values - ref).abs().max().item<float>(), 1e-5f);
  EXPECT_TRUE(torch::equal(p.values.eq(0), ref.eq(0)));
  const auto r = torch::rand_like(ref);
  (p.values * r).sum().backward();
  (ref * r).sum().backward();
  EXPECT_GT(xr.grad().abs().max().item<float>(), 0.1f);
  EXPECT_LT((x.grad() - xr.grad()).abs().max().item<float>(), 1e-5f);
}

TEST(Projection, BadShapesAndGridsAreRejected) {
  const auto g = square_grid();
  const std::vector<Eigen::Isometry3d> one{Eigen::Isometry3d::Identity()};
  EXPECT_THROW((void)lde::nn::project_to_learner(torch::zeros({1, 2, 8, 16}), one, g), c10::Error);
  EXPECT_THROW((void)lde::nn::project_to_learner(torch::zeros({2, 2, 16, 16}), one, g), c10::Error);
  EXPECT_THROW((void)lde::nn::project_to_learner(torch::zeros({2, 16, 16}), one, g), c10::Error);
  BevGrid bad = g;
  bad.res_m = 0.0;
  EXPECT_THROW((void)lde::nn::bev_warp_theta(bad, one[0]), lde::ConfigError);
  bad = g;
  bad.H = 0;
  EXPECT_THROW(lde::nn::validate_grid(bad), lde::ConfigError);
  bad = g;
  bad.range.x_min = std::nan("");
  EXPECT_THROW(lde::nn::validate_grid(bad), lde::ConfigError);
}

}  // namespace
