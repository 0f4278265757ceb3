#include "lde/nn/projection.hpp"

#include <algorithm>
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

namespace {

/// Bilinear sampling with precomputed taps, on channels-last CPU float32 maps: output cell o of
/// map n is Σ_k weight[n,o,k] · input[n, index[n,o,k], :] over the 4 corners (index −1: outside,
/// weight 0). A whole C-vector per tap, so the C innermost floats are read and written
/// contiguously (grid_sample's CPU kernel walks the cells per channel, with strided gathers on
/// channels-last maps). Backward sends each output gradient back along the same taps.
class TapSample : public torch::autograd::Function<TapSample> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& maps,
                               const torch::Tensor& index, const torch::Tensor& weight) {
    const auto in = maps.contiguous(torch::MemoryFormat::ChannelsLast);
    const std::int64_t n = in.size(0), c = in.size(1), hw = in.size(2) * in.size(3);
    auto out = torch::empty(in.sizes(), in.options(), torch::MemoryFormat::ChannelsLast);
    const float* src = in.data_ptr<float>();
    float* dst = out.data_ptr<float>();
    const std::int64_t* ix = index.data_ptr<std::int64_t>();
    const float* wt = weight.data_ptr<float>();
    at::parallel_for(0, n * hw, 512, [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t o = b; o < e; ++o) {
        const std::int64_t m = o / hw;
        float* y = dst + o * c;
        std::fill(y, y + c, 0.0f);
        for (int k = 0; k < 4; ++k) {
          const std::int64_t i = ix[4 * o + k];
          if (i < 0) continue;
          const float w = wt[4 * o + k];
          const float* x = src + (m * hw + i) * c;
          for (std::int64_t ch = 0; ch < c; ++ch) y[ch] += w * x[ch];
        }
      }
    });
    ctx->save_for_backward({index, weight});
    ctx->saved_data["sizes"] = in.sizes();
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto& index = saved[0];
    const auto& weight = saved[1];
    const auto sizes = ctx->saved_data["sizes"].toIntVector();
    const auto g = grads[0].contiguous(torch::MemoryFormat::ChannelsLast);
    const std::int64_t n = sizes[0], c = sizes[1], hw = sizes[2] * sizes[3];
    auto gx = torch::empty(sizes, g.options(), torch::MemoryFormat::ChannelsLast).zero_();
    const float* gs = g.data_ptr<float>();
    float* dst = gx.data_ptr<float>();
    const std::int64_t* ix = index.data_ptr<std::int64_t>();
    const float* wt = weight.data_ptr<float>();
    // Taps of different output cells share input cells: one map per task, no two writers.
    at::parallel_for(0, n, 1, [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t m = b; m < e; ++m) {
        for (std::int64_t o = m * hw; o < (m + 1) * hw; ++o) {
          const float* gy = gs + o * c;
          for (int k = 0; k < 4; ++k) {
            const std::int64_t i = ix[4 * o + k];
            if (i < 0) continue;
            const float w = wt[4 * o + k];
            float* x = dst + (m * hw + i) * c;
            for (std::int64_t ch = 0; ch < c; ++ch) x[ch] += w * gy[ch];
          }
        }
      }
    });
    return {gx, torch::Tensor(), torch::Tensor()};
  }
};

/// grid_sample's bilinear taps (align_corners = false, zeros outside) of a float64 N×H×W×2
/// sampling grid over maps of H×W cells, as (N·H·W)×4 source cells (row-major j·W + k; −1 outside)
/// and weights; cells where `valid` is false get none (their output is exactly 0).
std::pair<torch::Tensor, torch::Tensor> bilinear_taps(const torch::Tensor& sampling,
                                                      const torch::Tensor& valid, std::int64_t H,
                                                      std::int64_t W) {
  const auto g = sampling.contiguous();
  const auto v = valid.contiguous();
  const std::int64_t cells = g.numel() / 2;
  auto index = torch::empty({cells, 4}, torch::kInt64);
  auto weight = torch::empty({cells, 4}, torch::kFloat32);
  const double* gs = g.data_ptr<double>();
  const bool* vs = v.data_ptr<bool>();
  std::int64_t* is = index.data_ptr<std::int64_t>();
  float* ws = weight.data_ptr<float>();
  for (std::int64_t o = 0; o < cells; ++o) {
    std::int64_t* i = is + 4 * o;
    float* w = ws + 4 * o;
    std::fill(i, i + 4, std::int64_t{-1});
    std::fill(w, w + 4, 0.0f);
    if (!vs[o]) continue;
    // Unnormalise as grid_sample does (align_corners = false): u = -1 is the left edge of cell 0.
    const double x = ((gs[2 * o] + 1.0) * static_cast<double>(W) - 1.0) / 2.0;
    const double y = ((gs[2 * o + 1] + 1.0) * static_cast<double>(H) - 1.0) / 2.0;
    const double x0 = std::floor(x), y0 = std::floor(y);
    const double fx = x - x0, fy = y - y0;
    const double wts[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
    for (int k = 0; k < 4; ++k) {
      const std::int64_t cx = static_cast<std::int64_t>(x0) + (k & 1);
      const std::int64_t cy = static_cast<std::int64_t>(y0) + (k >> 1);
      if (cx < 0 || cx >= W || cy < 0 || cy >= H) continue;
      i[k] = cy * W + cx;
      w[k] = static_cast<float>(wts[k]);
    }
  }
  return {index, weight};
}

}  // namespace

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
  if (maps.device().is_cpu()) {
    // Channels-last in and out (the backbone's layout, and the fusion's: C innermost per cell).
    const auto [index, weight] = bilinear_taps(sampling, valid, grid.H, grid.W);
    return {TapSample::apply(maps, index, weight), valid};
  }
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
