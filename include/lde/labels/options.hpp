#pragma once
// The field lists (core/options.hpp) of the labels module's options: the FoV filter, SN, CPD and
// DOtA. Include this where those structs are read or written through the schema
// (opt::from_json / opt::to_json / opt::from_yaml / lde::cli::add_fields).

#include <array>
#include <string_view>
#include <utility>

#include "lde/core/options.hpp"
#include "lde/labels/cpd.hpp"
#include "lde/labels/dota.hpp"
#include "lde/labels/fov_filter.hpp"
#include "lde/labels/stat_norm.hpp"

namespace lde::labels {

constexpr std::array<std::pair<AgentWeighting, std::string_view>, 3> enum_names(AgentWeighting) {
  return {{{AgentWeighting::distance, "distance"},
           {AgentWeighting::inverse_distance, "inverse_distance"},
           {AgentWeighting::uniform, "uniform"}}};
}

/// The FoV filter's rules and parameters. Not in the list: the learner's sensor (sensor_origin,
/// range_m, horizontal_fov_deg, mount_height_m), which comes with each frame (options_for_lidar).
void describe(opt::Fields<ShrinkOptions>& f);
void describe(opt::Fields<FovFilterOptions>& f);

void describe(opt::Fields<StatNormOptions>& f);

void describe(opt::Fields<GroundOptions>& f);
void describe(opt::Fields<ClusterOptions>& f);
void describe(opt::Fields<BoxFitOptions>& f);
void describe(opt::Fields<SizeRange>& f);  // [lo, hi]
void describe(opt::Fields<ClassSize>& f);
void describe(opt::Fields<CpdSizeRules>& f);
void describe(opt::Fields<CssOptions>& f);
void describe(opt::Fields<CpdOptions>& f);

void describe(opt::Fields<DotaOptions>& f);

}  // namespace lde::labels
