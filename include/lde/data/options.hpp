#pragma once
// The field list (core/options.hpp) of the label-set FoV filter's options. Include this where
// LabelFilterOptions is read through the schema (opt::from_yaml, lde::cli::add_fields).
// data::to_json(LabelFilterOptions) keeps its own form (flat, with "learner LidarSpec" for the
// values taken per frame): it is the record label files carry.

#include "lde/core/options.hpp"
#include "lde/data/label_filter.hpp"
#include "lde/labels/options.hpp"

namespace lde::data {

/// fov (the filter's rules and parameters), min_score, range_m, beam_gap_auto; not show_progress
/// (how it is run, not what it computes).
void describe(opt::Fields<LabelFilterOptions>& f);

}  // namespace lde::data
