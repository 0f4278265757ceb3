#pragma once
// The field lists (core/options.hpp) of the adaptation options: how labels are made
// (LabelOptions, with the FoV filter, CPD and DOtA inside) and how a method fine-tunes
// (AdaptOptions, with the curriculum). One list each: the experiment YAML (`labels:`, `adapt:`),
// the flags of `lde labels` / `lde adapt`, their --help and the runner's stage keys all read it.

#include "lde/adapt/adapt.hpp"
#include "lde/adapt/labels.hpp"
#include "lde/core/options.hpp"

namespace lde::adapt {

void describe(opt::Fields<LabelOptions>& f);
void describe(opt::Fields<CurriculumStage>& f);
/// The options of a run, not how it is run: without max_steps, max_seconds, resume, device,
/// show_progress and stop (flags of their own), and without st_labels (the label options').
void describe(opt::Fields<AdaptOptions>& f);

}  // namespace lde::adapt
