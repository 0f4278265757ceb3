#pragma once
// Private to the runner: the paper's tables (I, I-b, II–V, L and the communication table C) from
// the runs' results, in the paper's layout (docs/experiments.md#tables).

#include <nlohmann/json.hpp>
#include <vector>

#include "lde/experiment/report.hpp"
#include "results.hpp"

namespace lde::experiment {

/// Every table the config asks for; `intervals` receives Table I-b's bootstrap intervals.
std::vector<Table> make_tables(const ExperimentConfig& config, const Matrix& matrix,
                               const pipeline::Plan& plan, const Results& results,
                               nlohmann::ordered_json& intervals);

}  // namespace lde::experiment
