#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "lde/comm/record.hpp"
#include "lde/comm/synthetic.hpp"
#include "lde/core/error.hpp"

namespace {

namespace lc = lde::comm;

lc::SyntheticScene scene(std::uint64_t seed) {
  lc::SyntheticOptions o;
  o.grid_h = o.grid_w = 32;
  o.res_m = 1.6;
  o.cavs = 3;
  o.channels = 4;
  return lc::make_synthetic_scene(o, seed);
}

TEST(SharingRecord, MirrorsTheSelection) {
  const auto sc = scene(1);
  lc::SharingOptions o;
  o.budget_ms = 0.05;
  const auto sel = lc::select_features(sc.inputs(), o);
  const auto r = lc::selection_record(sel, sc.links);
  EXPECT_EQ(r["policy"], "greedy");
  EXPECT_DOUBLE_EQ(r["budget_ms"].get<double>(), 0.05);
  EXPECT_DOUBLE_EQ(r["latency_ms"].get<double>(), sel.latency_used_s * 1e3);
  EXPECT_EQ(r["packet_bytes"].get<std::size_t>(), sel.packet_bytes);
  EXPECT_EQ(r["cells_sent"].get<std::size_t>(), sel.cells_sent);
  EXPECT_EQ(r["cells_total"].get<std::size_t>(), 64u * 3u);  // 8×8 cells of 4×4 grids, 3 CAVs
  ASSERT_EQ(r["cavs"].size(), 3u);
  std::size_t bytes = 0, cells = 0;
  for (std::size_t i = 0; i < 3; ++i) {
    const auto& c = r["cavs"][i];
    EXPECT_EQ(c["agent"].get<int>(), sel.cavs[i].agent_id);
    EXPECT_DOUBLE_EQ(c["rate_mbps"].get<double>(), sel.cavs[i].rate_bps * 1e-6);
    EXPECT_DOUBLE_EQ(c["distance_m"].get<double>(), sc.links[i].distance_m);
    bytes += c["packet_bytes"].get<std::size_t>();
    cells += c["cells"].get<std::size_t>();
  }
  EXPECT_EQ(bytes, sel.packet_bytes);
  EXPECT_EQ(cells, sel.cells_sent);
  EXPECT_THROW((void)lc::selection_record(sel, {}), lde::UsageError);

  o.policy = "full";
  o.budget_ms = std::numeric_limits<double>::infinity();
  EXPECT_TRUE(lc::selection_record(lc::select_features(sc.inputs(), o), sc.links)["budget_ms"].is_null());
}

TEST(SharingRecord, SummaryAveragesFramesAndCountsOverruns) {
  std::vector<nlohmann::json> recs;
  lc::SharingOptions o;
  o.budget_ms = 0.05;
  double bytes = 0, captured = 0, available = 0;
  for (std::uint64_t s = 0; s < 4; ++s) {
    const auto sc = scene(10 + s);
    const auto sel = lc::select_features(sc.inputs(), o);
    bytes += static_cast<double>(sel.packet_bytes);
    captured += sel.utility_captured;
    available += sel.utility_available;
    recs.push_back(lc::selection_record(sel, sc.links));
  }
  auto sum = lc::summarize_records(recs, "p.json");
  EXPECT_EQ(sum["frames"].get<int>(), 4);
  EXPECT_NEAR(sum["packet_bytes"].get<double>(), bytes / 4, 1e-9);
  EXPECT_NEAR(sum["utility_ratio"].get<double>(), captured / available, 1e-12);
  EXPECT_DOUBLE_EQ(sum["cavs_per_frame"].get<double>(), 3.0);
  EXPECT_EQ(sum["frames_over_budget"].get<int>(), 0);
  EXPECT_LE(sum["max_latency_ms"].get<double>(), 0.05 + 1e-12);

  EXPECT_TRUE(sum["utility_lp_ratio"].is_null());  // no bounds recorded
  auto bounded = recs;
  for (std::size_t i = 0; i < bounded.size(); ++i) {
    bounded[i]["utility_lp_bound"] = bounded[i]["utility_captured"].get<double>() * (i == 1 ? 2.0 : 1.0);
  }
  const auto sb = lc::summarize_records(bounded, "p.json");
  const double c1 = recs[1]["utility_captured"].get<double>();
  EXPECT_NEAR(sb["utility_lp_ratio"].get<double>(), captured / (captured + c1), 1e-12);
  EXPECT_NEAR(sb["utility_lp_ratio_worst_frame"].get<double>(), 0.5, 1e-12);

  recs[2]["latency_ms"] = 0.2;  // a frame over its budget is counted, not hidden
  EXPECT_EQ(lc::summarize_records(recs, "p.json")["frames_over_budget"].get<int>(), 1);
  EXPECT_TRUE(lc::summarize_records({}, "p.json").is_null());

  recs[1].erase("packet_bytes");
  try {
    (void)lc::summarize_records(recs, "p.json");
    FAIL() << "a record without packet_bytes was accepted";
  } catch (const lde::DataError& e) {
    EXPECT_NE(std::string(e.what()).find("frames[1].sharing.packet_bytes"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("p.json"), std::string::npos) << e.what();
  }
}

TEST(SharingRecord, OptionsJsonHasEveryPlannerAndChannelOption) {
  lc::SharingOptions o;
  o.policy = "where2comm";
  o.where2comm_kernel = 7;
  o.where2comm_sigma = 2.5;
  o.where2comm_threshold = 0.2;
  o.random_positive_only = true;
  const auto j = lc::to_json(o);
  EXPECT_EQ(j["policy"], "where2comm");
  EXPECT_EQ(j["where2comm"]["kernel"].get<int>(), 7);
  EXPECT_DOUBLE_EQ(j["where2comm"]["sigma"].get<double>(), 2.5);
  EXPECT_DOUBLE_EQ(j["where2comm"]["threshold"].get<double>(), 0.2);
  EXPECT_TRUE(j["random_positive_only"].get<bool>());
  EXPECT_DOUBLE_EQ(j["budget_ms"].get<double>(), 300.0);
  o.budget_ms = std::numeric_limits<double>::infinity();
  EXPECT_TRUE(lc::to_json(o)["budget_ms"].is_null());  // T = ∞
  lc::ChannelOptions c;
  c.min_distance_m = 2.0;
  const auto cj = lc::to_json(c);
  EXPECT_DOUBLE_EQ(cj["min_distance_m"].get<double>(), 2.0);
  EXPECT_DOUBLE_EQ(cj["path_loss_exponent"].get<double>(), 2.3);
  EXPECT_TRUE(cj["rayleigh_fading"].get<bool>());
}

TEST(SharingRecord, SummaryFormatsAsOneLinePlusTheLpBound) {
  EXPECT_EQ(lc::format_summary(nlohmann::json()), "");
  lc::SharingOptions o;
  o.budget_ms = 0.05;
  const auto sc = scene(3);
  auto rec = lc::selection_record(lc::select_features(sc.inputs(), o), sc.links);
  const std::string line = lc::format_summary(lc::summarize_records({rec}, "p.json"));
  EXPECT_EQ(line.rfind("sharing greedy, T = 0.05 ms, 1 frames, 3.00 CAVs/frame: ", 0), 0u) << line;
  EXPECT_EQ(std::count(line.begin(), line.end(), '\n'), 1) << line;
  rec["utility_lp_bound"] = rec["utility_captured"].get<double>() * 2;
  const std::string two = lc::format_summary(lc::summarize_records({rec}, "p.json"));
  EXPECT_NE(two.find("LP upper bound of problem (5): 0.5000 (worst frame 0.5000)"), std::string::npos) << two;
}

}  // namespace
