#pragma once
// The field lists (core/options.hpp) of the detector profile (nn/config.hpp): what
// config_from_yaml reads and to_yaml writes, in this order. Include it to read or write a profile
// or one of its sections through the schema (opt::from_yaml, opt::to_json, lde::cli::add_fields).

#include "lde/core/options.hpp"
#include "lde/nn/config.hpp"

namespace lde::nn {

void describe(opt::Fields<PillarOptions>& f);
void describe(opt::Fields<PfnOptions>& f);
void describe(opt::Fields<BackboneOptions>& f);
void describe(opt::Fields<AnchorOptions>& f);
void describe(opt::Fields<TargetOptions>& f);
void describe(opt::Fields<LossOptions>& f);
void describe(opt::Fields<PostOptions>& f);
void describe(opt::Fields<AugmentOptions>& f);
void describe(opt::Fields<TrainOptions>& f);
void describe(opt::Fields<DetectorConfig>& f);

}  // namespace lde::nn
