#pragma once
// Projection of agents' BEV maps into the learner's grid (docs/detector.md, paper §IV-A).
//
// Every agent computes its BEV features F_i (and utility map D_i) on its OWN grid: the same
// BevRange and shape as the learner's, but in its own sensor frame. To fuse, each map is warped
// into the learner's grid with the rigid 2-D part (x, y, yaw) of
//   T_learner_from_agent = T_world_from_learner⁻¹ · T_world_from_agent,
// with affine_grid + grid_sample's bilinear sampling (zeros outside; on the CPU the same taps run
// as a channels-last kernel of our own). Roll, pitch and z are ignored: BEV maps are upright.
//
// Grid convention (docs/architecture.md#conventions, lde::nn::BevGrid): H×W cells of res metres
// from (x_min, y_min); row j along y, column k along x; cell (j, k) has centre (x_min + (k+½)·res,
// y_min + (j+½)·res). With align_corners = false, grid_sample's normalised coordinate u ∈ [-1, 1]
// of the width axis is exactly the affine map u = 2·(x − x_min)/(W·res) − 1 (cell centres at
// u = (2k+1)/W − 1), and likewise v for y over the rows; the warp matrix below is derived in that
// normalised space.

#include <torch/torch.h>

#include <Eigen/Geometry>
#include <cstdint>
#include <span>

#include "lde/core/frame.hpp"
#include "lde/nn/pillars.hpp"  // BevGrid

namespace lde::nn {

/// Throws ConfigError (source "bev grid") for a non-positive size or resolution, or a non-finite origin.
void validate_grid(const BevGrid& grid);

/// T_learner_from_agent = T_world_from_learner⁻¹ · T_world_from_agent.
Eigen::Isometry3d relative_pose(const Eigen::Isometry3d& T_world_from_learner,
                                const Eigen::Isometry3d& T_world_from_agent);

/// The 2×3 affine matrix θ (float64) that affine_grid (align_corners = false) needs to sample an
/// agent's map at the learner's cells: for a learner cell with normalised coordinates n_L,
/// θ·[n_L; 1] is the normalised coordinate of the same world point in the agent's grid. With
/// S = diag(2/(W·res), 2/(H·res)), c the grid centre and (R, t) the 2-D rigid part of
/// T_agent_from_learner: θ = [S·R·S⁻¹ | S·(R·c + t − c)].
torch::Tensor bev_warp_theta(const BevGrid& grid, const Eigen::Isometry3d& T_learner_from_agent);

/// Agents' maps on the learner's grid.
struct ProjectedBev {
  torch::Tensor values;  // N×C×H×W float32: map i sampled at the learner's cell centres
  torch::Tensor valid;   // N×H×W bool: the learner's cell centre lies inside agent i's grid
};

/// Warps `maps` (N×C×H×W float32, map i on agent i's own grid `grid`) into the learner's grid:
/// bilinear, zeros outside. `T_learner_from_agent` has one pose per map. Shapes are checked
/// (TORCH_CHECK). Differentiable with respect to `maps`. On the CPU the values come channels-last
/// (grid_sample's sums with float64 taps, so within ~1e-6 of it); on other devices from
/// grid_sample, in its layout.
[[nodiscard]] ProjectedBev project_to_learner(const torch::Tensor& maps,
                                              std::span<const Eigen::Isometry3d> T_learner_from_agent,
                                              const BevGrid& grid);

}  // namespace lde::nn
