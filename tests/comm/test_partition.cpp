#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "lde/comm/partition.hpp"
#include "lde/core/error.hpp"

namespace lc = lde::comm;

TEST(Partition, RaggedLastCells) {
  const lc::CellPartition p(10, 9, 4, 4);
  EXPECT_EQ(p.rows(), 3);
  EXPECT_EQ(p.cols(), 3);
  EXPECT_EQ(p.cells(), 9u);
  EXPECT_EQ(p.grids(0), 16);
  const auto last = p.bounds(8);
  EXPECT_EQ(last.row0, 8);
  EXPECT_EQ(last.row1, 10);
  EXPECT_EQ(last.col0, 8);
  EXPECT_EQ(last.col1, 9);
  EXPECT_EQ(p.grids(8), 2);
  EXPECT_EQ(p.grids(2), 4 * 1);  // first row, last column: 4 rows × 1 column
  EXPECT_EQ(p.grids(6), 2 * 4);  // last row, first column
  int total = 0;
  for (std::uint32_t c = 0; c < p.cells(); ++c) {
    total += p.grids(c);
    const auto b = p.bounds(c);
    for (int j = b.row0; j < b.row1; ++j)
      for (int k = b.col0; k < b.col1; ++k) EXPECT_EQ(p.cell_of(j, k), c);
  }
  EXPECT_EQ(total, 90);
  EXPECT_EQ(lc::CellPartition(3, 3, 4, 4).cells(), 1u);  // one cell smaller than a_h × a_w
  EXPECT_THROW(lc::CellPartition(0, 4, 4, 4), lde::ConfigError);
  EXPECT_THROW(lc::CellPartition(4, 4, 0, 4), lde::ConfigError);
}

TEST(Partition, GapIsEquationFour) {
  const std::vector<float> cav{0.9f, 0.2f, 0.5f, 0.0f};
  const std::vector<float> ego{0.1f, 0.7f, 0.5f, 0.3f};
  std::vector<float> g(4);
  lc::utility_gap(cav, ego, g);
  EXPECT_FLOAT_EQ(g[0], 0.8f);
  EXPECT_EQ(g[1], 0.0f);  // the learner is more certain: no gain
  EXPECT_EQ(g[2], 0.0f);
  EXPECT_EQ(g[3], 0.0f);
  std::vector<float> wrong(3);
  EXPECT_THROW(lc::utility_gap(cav, ego, wrong), lde::DataError);
}

TEST(Partition, CellUtilitiesMatchReference) {
  std::mt19937 gen(3);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (auto [H, W, a, b] :
       {std::array{10, 9, 4, 4}, std::array{16, 16, 4, 4}, std::array{7, 13, 3, 5},
        std::array{5, 5, 1, 1}, std::array{6, 6, 8, 8}}) {
    const lc::CellPartition p(H, W, a, b);
    std::vector<float> cav(H * W), ego(H * W);
    for (auto& v : cav) v = u(gen);
    for (auto& v : ego) v = u(gen);
    const auto cells = lc::cell_gap_utilities(cav, ego, p);
    std::vector<double> ref(p.cells(), 0.0);
    for (int j = 0; j < H; ++j)
      for (int k = 0; k < W; ++k)
        ref[(j / a) * p.cols() + k / b] +=
            std::max(0.0, double(cav[j * W + k]) - double(ego[j * W + k]));
    ASSERT_EQ(cells.size(), ref.size());
    for (std::size_t c = 0; c < ref.size(); ++c)
      EXPECT_NEAR(cells[c], ref[c], 1e-5) << H << "x" << W << " cell " << c;
    std::vector<float> gap(H * W);
    lc::utility_gap(cav, ego, gap);
    const auto sums = lc::cell_sums(gap, p);
    for (std::size_t c = 0; c < ref.size(); ++c) EXPECT_NEAR(sums[c], ref[c], 1e-5);
  }
}

TEST(Partition, ZeroGapCellsAreExactlyZero) {
  const lc::CellPartition p(8, 8, 4, 4);
  std::vector<float> ego(64, 0.5f), cav(64, 0.25f);
  cav[9] = 0.75f;  // cell 0 only
  const auto u = lc::cell_gap_utilities(cav, ego, p);
  EXPECT_FLOAT_EQ(static_cast<float>(u[0]), 0.25f);
  EXPECT_EQ(u[1], 0.0);
  EXPECT_EQ(u[2], 0.0);
  EXPECT_EQ(u[3], 0.0);
}

TEST(Partition, GridMask) {
  const lc::CellPartition p(5, 6, 2, 4);  // rows 3, cols 2
  const std::vector<std::uint32_t> cells{1, 4};
  const auto m = lc::grid_mask(cells, p);
  ASSERT_EQ(m.size(), 30u);
  int ones = 0;
  for (int j = 0; j < 5; ++j)
    for (int k = 0; k < 6; ++k) {
      const bool in = (j < 2 && k >= 4) || (j == 4 && k < 4);
      EXPECT_EQ(m[j * 6 + k], in ? 1 : 0) << j << "," << k;
      ones += m[j * 6 + k];
    }
  EXPECT_EQ(ones, p.grids(1) + p.grids(4));
  const std::vector<std::uint32_t> bad{6};
  EXPECT_THROW((void)lc::grid_mask(bad, p), lde::DataError);
}

TEST(Partition, CheckUnitMap) {
  std::vector<float> m(12, 0.5f);
  EXPECT_NO_THROW(lc::check_unit_map(m, 3, 4, "D"));
  EXPECT_THROW(lc::check_unit_map(m, 4, 4, "D"), lde::DataError);
  m[7] = std::nanf("");
  EXPECT_THROW(lc::check_unit_map(m, 3, 4, "D"), lde::DataError);
  m[7] = 1.5f;
  EXPECT_THROW(lc::check_unit_map(m, 3, 4, "D"), lde::DataError);
  m[7] = -0.01f;
  EXPECT_THROW(lc::check_unit_map(m, 3, 4, "D"), lde::DataError);
  m[7] = 1.0f;
  m[0] = 0.0f;
  EXPECT_NO_THROW(lc::check_unit_map(m, 3, 4, "D"));
  try {
    m[5] = INFINITY;
    lc::check_unit_map(m, 3, 4, "D_ego");
    FAIL();
  } catch (const lde::DataError& e) {
    EXPECT_EQ(e.path(), "D_ego");
    EXPECT_EQ(e.field(), "row 1 col 1");
  }
}
