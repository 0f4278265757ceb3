#pragma once
// Private to the runner: what each finished run measured, read back from its stages' artefacts.

#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lde/eval/bootstrap.hpp"
#include "matrix.hpp"

namespace lde::experiment {

struct RunResult {
  bool done = false;                        // its test evaluation is complete
  double ap30 = 0, ap50 = 0, ap70 = 0;      // test AP
  std::vector<eval::MatchedFrame> matched;  // test frames in split order (thresholds 0.3, 0.5)
  nlohmann::ordered_json curve = nlohmann::ordered_json::array();  // val AP per epoch
  std::optional<double> val50;    // val AP@0.5 of the last epoch (the evaluated model)
  nlohmann::ordered_json labels;  // quality and sharing of its label set (null: none)
};

struct Results {
  std::map<int, RunResult> runs;                             // by run index
  std::map<std::string, std::vector<std::string>> clusters;  // domain → sequence of each test frame
  const RunResult& at(int run) const { return runs.at(run); }
};

/// Every run's result, from whatever of its stages is complete.
Results collect_results(Workspace& ws, const Matrix& matrix);

}  // namespace lde::experiment
