#pragma once
// The sharing accounting as JSON: one record per frame (written into each frame of a detections
// file by `lde detect --share ...`) and their summary (printed by `lde eval` beside the AP).

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "lde/comm/channel.hpp"
#include "lde/comm/sharing.hpp"

namespace lde::comm {

/// One frame: {"policy", "budget_ms" (null for T = ∞), "latency_ms", "packet_bytes",
/// "request_bytes", "cells_sent", "cells_total" (cells of the partition × CAVs),
/// "utility_captured", "utility_available", "cavs": [{"agent", "distance_m", "rate_mbps",
/// "packet_bytes", "request_bytes", "cells", "latency_ms", "utility"}]}. `links` aligned with
/// selection.cavs.
[[nodiscard]] nlohmann::json selection_record(const SelectionResult& selection,
                                              const std::vector<LinkState>& links);

/// Summary of per-frame records: {"frames", "policy", "budget_ms", "cavs_per_frame", and the
/// per-frame means "packet_bytes", "request_bytes", "cells_sent", "latency_ms",
/// "utility_captured", "utility_available", "utility_ratio" (Σ captured / Σ available, null when
/// nothing was available), "max_latency_ms", "frames_over_budget", and when every record has
/// "utility_lp_bound": "utility_lp_ratio" (Σ captured / Σ bound) and
/// "utility_lp_ratio_worst_frame" (else null)}. Throws DataError (`source`,
/// "frames[i].sharing.<key>") for a record missing a number; null for no records.
[[nodiscard]] nlohmann::json summarize_records(const std::vector<nlohmann::json>& records,
                                               const std::string& source);

/// Every option of the planner and of the channel as JSON, for provenance (`budget_ms` null for
/// T = ∞; where2comm's kernel, σ and threshold, the random policy's seed and candidate rule).
[[nodiscard]] nlohmann::json to_json(const SharingOptions& options);
[[nodiscard]] nlohmann::json to_json(const ChannelOptions& options);

/// The summary of `summarize_records` as the lines `lde detect --share` and `lde eval` print:
/// policy, T, bytes, cells, latency, frames over T, utility captured (and the LP bound when
/// recorded). Empty for a null summary.
[[nodiscard]] std::string format_summary(const nlohmann::json& summary);

}  // namespace lde::comm
