#include "lde/comm/partition.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cmath>

#include "lde/core/error.hpp"

namespace lde::comm {

CellPartition::CellPartition(int grid_h, int grid_w, int cell_h, int cell_w)
    : grid_h_(grid_h), grid_w_(grid_w), cell_h_(cell_h), cell_w_(cell_w) {
  if (grid_h < 1 || grid_w < 1)
    throw ConfigError("", "grid", fmt::format("grid {}x{} must be at least 1x1", grid_h, grid_w));
  if (grid_h > 65535 || grid_w > 65535)
    throw ConfigError("", "grid",
                      fmt::format("grid {}x{} exceeds 65535 on a side", grid_h, grid_w));
  if (cell_h < 1 || cell_w < 1 || cell_h > 65535 || cell_w > 65535)
    throw ConfigError("", "sharing.cell",
                      fmt::format("cell {}x{} must be between 1 and 65535 grids", cell_h, cell_w));
  rows_ = (grid_h + cell_h - 1) / cell_h;
  cols_ = (grid_w + cell_w - 1) / cell_w;
}

CellPartition::Bounds CellPartition::bounds(std::uint32_t c) const {
  const int p = static_cast<int>(c / cols_), q = static_cast<int>(c % cols_);
  return {p * cell_h_, std::min((p + 1) * cell_h_, grid_h_), q * cell_w_,
          std::min((q + 1) * cell_w_, grid_w_)};
}

void check_unit_map(std::span<const float> map, int grid_h, int grid_w, const std::string& what) {
  const std::size_t n = static_cast<std::size_t>(grid_h) * grid_w;
  if (map.size() != n)
    throw DataError(
        what, "size",
        fmt::format("has {} values, expected H×W = {}×{} = {}", map.size(), grid_h, grid_w, n));
  // Branch-free integer scan (vectorises); find the culprit only when something is wrong. As
  // bits, [+0, 1] is 0 … 0x3f800000; −0 is 0x80000000; negatives, > 1, Inf and NaN are all else.
  std::uint32_t bad = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const auto u = std::bit_cast<std::uint32_t>(map[k]);
    bad |= static_cast<std::uint32_t>(!((u <= 0x3f800000u) | (u == 0x80000000u)));
  }
  if (bad == 0) return;
  for (std::size_t k = 0; k < n; ++k) {
    const float v = map[k];
    if (!(v >= 0.0f && v <= 1.0f))
      throw DataError(what, fmt::format("row {} col {}", k / grid_w, k % grid_w),
                      fmt::format("value {} is not in [0, 1]", v));
  }
}

void utility_gap(std::span<const float> d_cav, std::span<const float> d_ego, std::span<float> out) {
  if (d_cav.size() != d_ego.size() || out.size() != d_cav.size())
    throw DataError("utility maps", "size", "D_cav, D_ego and the output differ in size");
  for (std::size_t k = 0; k < d_cav.size(); ++k) out[k] = std::max(d_cav[k] - d_ego[k], 0.0f);
}

std::vector<double> cell_gap_utilities(std::span<const float> d_cav, std::span<const float> d_ego,
                                       const CellPartition& part) {
  const std::size_t n = static_cast<std::size_t>(part.grid_h()) * part.grid_w();
  if (d_cav.size() != n || d_ego.size() != n)
    throw DataError("utility maps", "size", fmt::format("expected {} values", n));
  std::vector<double> u(part.cells(), 0.0);
  std::vector<float> gap_row(part.grid_w());
  const int W = part.grid_w(), cw = part.cell_w();
  for (int j = 0; j < part.grid_h(); ++j) {
    const float* a = d_cav.data() + static_cast<std::size_t>(j) * W;
    const float* b = d_ego.data() + static_cast<std::size_t>(j) * W;
    for (int k = 0; k < W; ++k) gap_row[k] = std::max(a[k] - b[k], 0.0f);  // eq. (4)
    // Each cell's part of this row summed in float (≤ a_w terms), the rows added in double.
    double* urow = u.data() + static_cast<std::size_t>(j / part.cell_h()) * part.cols();
    for (int q = 0; q < part.cols(); ++q) {
      const int k1 = std::min(W, (q + 1) * cw);
      float s = 0.0f;
      for (int k = q * cw; k < k1; ++k) s += gap_row[k];
      urow[q] += s;
    }
  }
  return u;
}

std::vector<double> cell_sums(std::span<const float> map, const CellPartition& part) {
  const std::size_t n = static_cast<std::size_t>(part.grid_h()) * part.grid_w();
  if (map.size() != n) throw DataError("map", "size", fmt::format("expected {} values", n));
  std::vector<double> u(part.cells(), 0.0);
  for (int j = 0; j < part.grid_h(); ++j)
    for (int k = 0; k < part.grid_w(); ++k)
      u[part.cell_of(j, k)] += map[static_cast<std::size_t>(j) * part.grid_w() + k];
  return u;
}

std::vector<std::uint8_t> grid_mask(std::span<const std::uint32_t> cells,
                                    const CellPartition& part) {
  std::vector<std::uint8_t> mask(static_cast<std::size_t>(part.grid_h()) * part.grid_w(), 0);
  for (std::uint32_t c : cells) {
    if (c >= part.cells())
      throw DataError("selection", "cells",
                      fmt::format("cell {} is outside the {} cells", c, part.cells()));
    const auto b = part.bounds(c);
    for (int j = b.row0; j < b.row1; ++j)
      std::fill_n(mask.begin() + static_cast<std::ptrdiff_t>(j) * part.grid_w() + b.col0,
                  b.col1 - b.col0, std::uint8_t{1});
  }
  return mask;
}

}  // namespace lde::comm
