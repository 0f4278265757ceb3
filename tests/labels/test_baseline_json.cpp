#include <gtest/gtest.h>

#include <string>

#include "lde/core/error.hpp"
#include "lde/labels/baseline_json.hpp"

namespace lde::labels {
namespace {

using nlohmann::json;

std::string key_of_error(const auto& read) {
  try {
    read();
  } catch (const ConfigError& e) {
    return e.key();
  }
  return "";
}

TEST(BaselineJson, DefaultsRoundTrip) {
  EXPECT_EQ(to_json(cpd_options_from_json(json(to_json(CpdOptions{})))), to_json(CpdOptions{}));
  EXPECT_EQ(to_json(dota_options_from_json(json(to_json(DotaOptions{})))), to_json(DotaOptions{}));
  EXPECT_EQ(to_json(stat_norm_options_from_json(json(to_json(StatNormOptions{})))),
            to_json(StatNormOptions{}));
  // An empty object is the defaults.
  EXPECT_EQ(to_json(cpd_options_from_json(json::object())), to_json(CpdOptions{}));
  EXPECT_EQ(to_json(CpdOptions{})["css"]["template_lwh_m"], json::parse("[5.065, 1.86, 1.49]"));
}

TEST(BaselineJson, NestedKeysOverrideTheirFieldOnly) {
  const CpdOptions o = cpd_options_from_json(json::parse(R"({
      "cluster": {"radius_m": 0.7},
      "sizes": {"vehicle": {"w": [0.2, 3.0]}},
      "css": {"occupancy_parts": [7, 5]},
      "orient_to_prototype": false})"));
  EXPECT_EQ(o.cluster.radius_m, 0.7);
  EXPECT_EQ(o.cluster.core_min_points, 10);
  EXPECT_EQ(o.sizes.vehicle.w.lo, 0.2);
  EXPECT_EQ(o.sizes.vehicle.l.hi, 8.0);
  EXPECT_EQ(o.css.occupancy_parts, (std::vector<int>{7, 5}));
  EXPECT_FALSE(o.orient_to_prototype);
  const DotaOptions d = dota_options_from_json(json::parse(R"({"weighting": "uniform"})"));
  EXPECT_EQ(d.weighting, AgentWeighting::uniform);
  EXPECT_EQ(agent_weighting_from_string("inverse_distance"), AgentWeighting::inverse_distance);
}

TEST(BaselineJson, BadKeysTypesAndValuesNameTheKeyAndFile) {
  EXPECT_EQ(key_of_error(
                [] { (void)cpd_options_from_json(json::parse(R"({"cluster": {"radius": 1}})")); }),
            "cpd.cluster.radius");
  EXPECT_EQ(key_of_error([] {
              (void)cpd_options_from_json(json::parse(R"({"cluster": {"core_min_points": 2.5}})"));
            }),
            "cpd.cluster.core_min_points");
  EXPECT_EQ(key_of_error([] {
              (void)cpd_options_from_json(json::parse(R"({"sizes": {"vehicle": {"w": [1]}}})"));
            }),
            "cpd.sizes.vehicle.w");
  EXPECT_EQ(key_of_error(
                [] { (void)dota_options_from_json(json::parse(R"({"weighting": "closest"})")); }),
            "dota.weighting");
  EXPECT_EQ(
      key_of_error([] { (void)stat_norm_options_from_json(json::parse(R"({"delta_l": 0.3})")); }),
      "sn.delta_l");
  EXPECT_EQ(key_of_error([] { (void)cpd_options_from_json(json::parse(R"({"ground": 3})")); }),
            "cpd.ground");
  // Out of range: validate's key, with the file.
  try {
    (void)dota_options_from_json(json::parse(R"({"max_outer": -1})"), "configs/dota.json");
    FAIL() << "no throw";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "dota.max_outer");
    EXPECT_EQ(e.source(), "configs/dota.json");
    EXPECT_EQ(std::string(e.what()).find("dota.max_outer: dota.max_outer"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("configs/dota.json"), std::string::npos);
  }
}

}  // namespace
}  // namespace lde::labels

namespace lde::labels {
namespace {

// What to_json wrote before the options schema (commit 7777637's parent, dumped by a program
// linked against that build): label-file provenance and label cache keys depend on every byte.
TEST(BaselineJson, ToJsonIsByteIdenticalToTheHandWrittenOne) {
  EXPECT_EQ(to_json(CpdOptions{}).dump(),
            R"({"ground":{"iterations":3,"lowest_points":20,"seed_band_m":0.4,"distance_m":0.2,)"
            R"("min_normal_z":0.9},"cluster":{"radius_m":0.5,"core_min_points":10,)"
            R"("min_cluster_points":5,"max_height_m":4.0},"fit":{"low_offset_m":0.2,)"
            R"("min_volume_m3":0.1,"max_volume_m3":200.0,"min_height_m":0.3,"max_length_m":10.0,)"
            R"("refined_min_height_m":1.3},"sizes":{"max_top_m":3.0,"max_width_m":3.0,)"
            R"("max_length_m":12.0,"dis_small":{"l":[0.0,12.0],"w":[0.0,12.0],"h":[0.0,0.8]},)"
            R"("pedestrian":{"l":[0.2,1.0],"w":[0.2,1.0],"h":[0.8,2.3]},"cyclist":{"l":[1.3,2.5],)"
            R"("w":[0.5,1.0],"h":[1.4,2.0]},"vehicle":{"l":[0.5,8.0],"w":[0.5,3.0],"h":[1.0,3.0]},)"
            R"("dis_large":{"l":[0.0,12.0],"w":[0.0,12.0],"h":[3.0,12.0]}},"css":{)"
            R"("max_distance_m":80.0,"occupancy_parts":[9,7,5],"occupancy_min_points":2,)"
            R"("template_lwh_m":[5.065,1.86,1.49],"max_kl":0.05,"weights":[1.0,1.0,1.0]},)"
            R"("prototype_css":0.8,"max_prototypes":10,"discard_css":0.5,"full_weight_css":0.7,)"
            R"("max_range_m":75.0,"refine":true,"orient_to_prototype":true})");
  EXPECT_EQ(to_json(DotaOptions{}).dump(),
            R"({"ground":{"iterations":3,"lowest_points":20,"seed_band_m":0.4,"distance_m":0.2,)"
            R"("min_normal_z":0.9},"remove_ground":true,"detection_score_threshold":0.2,)"
            R"("overlap_iou":0.15,"max_outer":0.1,"min_inner":0.7,"weighting":"distance",)"
            R"("mbe_filter":true})");
  EXPECT_EQ(to_json(StatNormOptions{}).dump(),
            R"({"delta_l_m":0.0,"delta_w_m":0.0,"delta_h_m":0.0,"keep_bottom":true})");
  CpdOptions c;
  c.cluster.radius_m = 0.7;
  c.sizes.vehicle.w = {0.2, 3.25};
  c.css.occupancy_parts = {7, 5};
  c.css.weights = {0.5, 1.0 / 3, 2};
  c.orient_to_prototype = false;
  c.ground.distance_m = 0.15;
  c.max_prototypes = 3;
  EXPECT_EQ(
      to_json(c).dump(),
      R"({"ground":{"iterations":3,"lowest_points":20,"seed_band_m":0.4,"distance_m":0.15,"mi)"
      R"(n_normal_z":0.9},"cluster":{"radius_m":0.7,"core_min_points":10,"min_cluster_points")"
      R"(:5,"max_height_m":4.0},"fit":{"low_offset_m":0.2,"min_volume_m3":0.1,"max_volume_m3")"
      R"(:200.0,"min_height_m":0.3,"max_length_m":10.0,"refined_min_height_m":1.3},"sizes":{")"
      R"(max_top_m":3.0,"max_width_m":3.0,"max_length_m":12.0,"dis_small":{"l":[0.0,12.0],"w")"
      R"(:[0.0,12.0],"h":[0.0,0.8]},"pedestrian":{"l":[0.2,1.0],"w":[0.2,1.0],"h":[0.8,2.3]},)"
      R"("cyclist":{"l":[1.3,2.5],"w":[0.5,1.0],"h":[1.4,2.0]},"vehicle":{"l":[0.5,8.0],"w":[)"
      R"(0.2,3.25],"h":[1.0,3.0]},"dis_large":{"l":[0.0,12.0],"w":[0.0,12.0],"h":[3.0,12.0]}})"
      R"(,"css":{"max_distance_m":80.0,"occupancy_parts":[7,5],"occupancy_min_points":2,"temp)"
      R"(late_lwh_m":[5.065,1.86,1.49],"max_kl":0.05,"weights":[0.5,0.3333333333333333,2.0]},)"
      R"("prototype_css":0.8,"max_prototypes":3,"discard_css":0.5,"full_weight_css":0.7,"max_)"
      R"(range_m":75.0,"refine":true,"orient_to_prototype":false})");
  DotaOptions d;
  d.weighting = AgentWeighting::inverse_distance;
  d.overlap_iou = 0.3;
  d.remove_ground = false;
  EXPECT_EQ(to_json(d).dump(),
            R"({"ground":{"iterations":3,"lowest_points":20,"seed_band_m":0.4,"distance_m":0.2,)"
            R"("min_normal_z":0.9},"remove_ground":false,"detection_score_threshold":0.2,)"
            R"("overlap_iou":0.3,"max_outer":0.1,"min_inner":0.7,"weighting":"inverse_distance",)"
            R"("mbe_filter":true})");
  StatNormOptions s;
  s.delta_l_m = -0.35;
  s.delta_h_m = 0.1;
  s.keep_bottom = false;
  EXPECT_EQ(to_json(s).dump(),
            R"({"delta_l_m":-0.35,"delta_w_m":0.0,"delta_h_m":0.1,"keep_bottom":false})");
}

}  // namespace
}  // namespace lde::labels
