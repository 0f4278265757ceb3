#pragma once
// Statistics of a dataset split (`lde info`): frames, points per agent, objects per frame, how
// many vehicles in the learner's BEV range the learner sees versus all agents together (the room
// collaborative perception has to help), mean object sizes. Works on any core::Dataset.

#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"
#include "lde/core/progress.hpp"

namespace lde::sim {

struct SizeStats {
  std::size_t count = 0;  // distinct objects (sequence, id)
  double mean_l = 0, mean_w = 0, mean_h = 0;
  double sd_l = 0, sd_w = 0, sd_h = 0;
};

struct SplitSummary {
  std::string split;
  std::size_t frames = 0;  // frames summarised
  std::size_t sequences = 0;
  double agents_per_frame = 0;
  double learner_points = 0;  // mean points in the learner's scan
  double other_points = 0;    // mean points per scan of the other agents (0 when none)
  std::map<std::string, double> points_by_kind;  // vehicle / infrastructure: mean per scan
  double vehicles_per_frame = 0;
  double pedestrians_per_frame = 0;
  // Vehicles inside the learner's BEV range, per frame: all, seen (≥ min_points) by the learner,
  // seen by any agent.
  double in_range = 0, seen_by_learner = 0, seen_by_any = 0;
  double learner_over_any = 0;             // Σ seen_by_learner / Σ seen_by_any
  std::map<std::string, SizeStats> sizes;  // "vehicle" (all types), then per type
};

struct SummaryOptions {
  std::size_t max_frames = 0;    // per split, evenly spaced; 0 = every frame
  std::uint32_t min_points = 1;  // "seen": at least this many points (docs/evaluation.md)
  ProgressOptions progress;
};

/// Summarises one split (UsageError for an unknown split name).
[[nodiscard]] SplitSummary summarize_split(const core::Dataset& dataset, const std::string& split,
                                           const SummaryOptions& options = {});

}  // namespace lde::sim
