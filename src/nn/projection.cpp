#include "lde/nn/projection.hpp"

#include <cmath>

#include "lde/core/box.hpp"
#include "lde/core/error.hpp"

namespace lde::nn {

void validate_grid(const BevGrid& grid) {
  if (grid.H <= 0) throw ConfigError("bev grid", "H", "must be > 0");
  if (grid.W <= 0) throw ConfigError("bev grid", "W", "must be > 0");
  if (!(std::isfinite(grid.res_m) && grid.res_m > 0)) {
    throw ConfigError("bev grid", "res_m", "must be finite and > 0");
  }
  if (!(std::isfinite(grid.range.x_min) && std::isfinite(grid.range.y_min))) {
    throw ConfigError("bev grid", "range", "x_min and y_min must be finite");
  }
}

Eigen::Isometry3d relative_pose(const Eigen::Isometry3d& T_world_from_learner,
                                const Eigen::Isometry3d& T_world_from_agent) {
  return T_world_from_learner.inverse() * T_world_from_agent;
}

torch::Tensor bev_warp_theta(const BevGrid& grid, const Eigen::Isometry3d& T_learner_from_agent) {
  validate_grid(grid);
  // The agent samples itself at the learner's cells, so the map needed goes learner -> agent.
  const Eigen::Isometry3d T_agent_from_learner = T_learner_from_agent.inverse();
  const double yaw = core::yaw_of(T_agent_from_learner);
  Eigen::Matrix2d R;
  R << std::cos(yaw), -std::sin(yaw), std::sin(yaw), std::cos(yaw);
  const Eigen::Vector2d t = T_agent_from_learner.translation().head<2>();
  // The extent is W·res × H·res from the origin (cell centres at x_min + (k+½)·res).
  const double width_m = grid.W * grid.res_m, height_m = grid.H * grid.res_m;
  const Eigen::Vector2d c{grid.range.x_min + 0.5 * width_m, grid.range.y_min + 0.5 * height_m};
  const Eigen::Vector2d s{2.0 / width_m, 2.0 / height_m};
  // n_A = S·(R·(S⁻¹·n_L + c) + t − c) = S·R·S⁻¹·n_L + S·(R·c + t − c)
  const Eigen::Matrix2d A = s.asDiagonal() * R * s.cwiseInverse().asDiagonal();
  const Eigen::Vector2d b = s.asDiagonal() * (R * c + t - c);
  auto theta = torch::empty({2, 3}, torch::kFloat64);
  auto a = theta.accessor<double, 2>();
  for (int i = 0; i < 2; ++i) {
    a[i][0] = A(i, 0);
    a[i][1] = A(i, 1);
    a[i][2] = b(i);
  }
  return theta;
}

ProjectedBev project_to_learner(const torch::Tensor& maps,
                                std::span<const Eigen::Isometry3d> T_learner_from_agent,
                                const BevGrid& grid) {
  validate_grid(grid);
  TORCH_CHECK(maps.dim() == 4, "project_to_learner: maps must be N×C×H×W, got ", maps.sizes());
  TORCH_CHECK(maps.scalar_type() == torch::kFloat32, "project_to_learner: maps must be float32");
  TORCH_CHECK(maps.size(2) == grid.H && maps.size(3) == grid.W,
              "project_to_learner: maps are ", maps.size(2), "×", maps.size(3), " but the grid is ",
              grid.H, "×", grid.W);
  const auto n = maps.size(0);
  TORCH_CHECK(static_cast<std::int64_t>(T_learner_from_agent.size()) == n,
              "project_to_learner: ", n, " maps but ", T_learner_from_agent.size(), " poses");
  if (n == 0) {
    return {maps.clone(), torch::zeros({0, grid.H, grid.W}, torch::kBool)};
  }
  std::vector<torch::Tensor> thetas;
  thetas.reserve(static_cast<std::size_t>(n));
  for (const auto& T : T_learner_from_agent) thetas.push_back(bev_warp_theta(grid, T));
  // The sampling grid is built in float64 (cell coordinates stay exact to ~1e-12 cells) and
  // only then rounded to the maps' dtype.
  const auto sampling = torch::nn::functional::affine_grid(
      torch::stack(thetas), {n, maps.size(1), grid.H, grid.W}, /*align_corners=*/false);
  const auto valid = (sampling.abs() <= 1.0).all(/*dim=*/3);
  namespace F = torch::nn::functional;
  auto values = F::grid_sample(maps, sampling.to(maps.dtype()).to(maps.device()),
                               F::GridSampleFuncOptions()
                                   .mode(torch::kBilinear)
                                   .padding_mode(torch::kZeros)
                                   .align_corners(false));
  // Cells outside the agent's grid are exactly zero (float rounding of the sampling grid can
  // otherwise leak a ~1e-7 bilinear weight from the border cell).
  const auto valid_d = valid.to(maps.device());
  values = values * valid_d.unsqueeze(1).to(values.dtype());
  return {values, valid_d};
}

}  // namespace lde::nn
