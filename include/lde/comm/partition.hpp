#pragma once
// Utility gap (eq. 4) and the cell partition of the learner's BEV grid (paper §IV-B).

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace lde::comm {

/// The H×W grid cut into blocks of cell_h × cell_w grids, row-major cell index p·cols + q.
/// When H (W) is not a multiple of cell_h (cell_w) the last row (column) of cells is smaller.
class CellPartition {
 public:
  CellPartition() = default;
  /// Throws ConfigError when a size is < 1 or a cell is larger than 65535 grids on a side.
  CellPartition(int grid_h, int grid_w, int cell_h, int cell_w);

  int grid_h() const { return grid_h_; }
  int grid_w() const { return grid_w_; }
  int cell_h() const { return cell_h_; }
  int cell_w() const { return cell_w_; }
  int rows() const { return rows_; }  // C_h = ceil(H / a_h)
  int cols() const { return cols_; }  // C_w = ceil(W / a_w)
  std::uint32_t cells() const { return static_cast<std::uint32_t>(rows_) * cols_; }

  /// Grid rows [row0, row1) and columns [col0, col1) of cell `c` (c < cells()).
  struct Bounds {
    int row0, row1, col0, col1;
    int grids() const { return (row1 - row0) * (col1 - col0); }
  };
  Bounds bounds(std::uint32_t c) const;
  /// Number of grids of cell `c` (a_h·a_w, fewer for the ragged last row/column).
  int grids(std::uint32_t c) const { return bounds(c).grids(); }
  /// The cell holding grid (row, col).
  std::uint32_t cell_of(int row, int col) const {
    return static_cast<std::uint32_t>(row / cell_h_) * cols_ + col / cell_w_;
  }
  bool operator==(const CellPartition&) const = default;

 private:
  int grid_h_ = 0, grid_w_ = 0, cell_h_ = 1, cell_w_ = 1, rows_ = 0, cols_ = 0;
};

/// Checks an H×W map: the right size, every value finite and in [0, 1] (a utility / confidence
/// map is a sigmoid output). Throws DataError naming `what` and the first bad index.
void check_unit_map(std::span<const float> map, int grid_h, int grid_w, const std::string& what);

/// Eq. (4): G = max(D_cav − D_ego, 0) element-wise. `out` has the size of the inputs.
void utility_gap(std::span<const float> d_cav, std::span<const float> d_ego, std::span<float> out);

/// Cell utilities Σ_{(j,k) ∈ Ω_c} G_{j,k} of the gap of `d_cav` over `d_ego` (both H×W, learner
/// grid), without materialising G. Sums in double. Inputs are not validated here (see
/// check_unit_map).
[[nodiscard]] std::vector<double> cell_gap_utilities(std::span<const float> d_cav,
                                                     std::span<const float> d_ego,
                                                     const CellPartition& partition);

/// Cell sums of an arbitrary H×W map (e.g. a gap computed elsewhere).
[[nodiscard]] std::vector<double> cell_sums(std::span<const float> map,
                                            const CellPartition& partition);

/// S_i of eq. (6): an H×W 0/1 mask with the grids of `cells` set.
[[nodiscard]] std::vector<std::uint8_t> grid_mask(std::span<const std::uint32_t> cells,
                                                  const CellPartition& partition);

}  // namespace lde::comm
