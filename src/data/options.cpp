#include "lde/data/options.hpp"

namespace lde::data {

void describe(opt::Fields<LabelFilterOptions>& f) {
  using O = LabelFilterOptions;
  f("fov", &O::fov, "FoV filter, paper §IV-C");
  f("min_score", &O::min_score, "labels below this score are dropped first; 0: none").ge(0).le(1);
  f("range_m", &O::range_m, "LiDAR range, m (default: the learner's LidarSpec)").gt(0);
  f("beam_gap_auto", &O::beam_gap_auto,
    "beam-gap fill with the learner LiDAR's mean beam spacing (overrides fov.beam_gap_deg)");
}

}  // namespace lde::data
