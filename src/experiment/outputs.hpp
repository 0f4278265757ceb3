#pragma once
// Private to the runner: the experiment's outputs — results.json (every number), tables.md and the
// self-contained report.html with its figures — written from every finished run.

#include "lde/experiment/runner.hpp"
#include "results.hpp"

namespace lde::experiment {

/// Writes OUT/results.json, OUT/tables.md, OUT/report.html (and OUT/figures/); sets the paths and
/// whether every run is complete in `summary`.
void write_outputs(Workspace& ws, const Matrix& matrix, bool complete, RunSummary& summary);

}  // namespace lde::experiment
