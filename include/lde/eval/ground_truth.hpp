#pragma once
// The learner's ground truth (docs/evaluation.md#ground-truth-the-visibility-rule): the objects of
// a frame, in the learner's sensor frame, that lie inside the learner's BEV range and that the
// visibility rule admits. The same rule defines the ground truth of AP and of label
// recall/precision (paper Table II).

#include <cstdint>
#include <string>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"

namespace lde::eval {

struct GroundTruthOptions {
  /// An object counts when it has at least this many LiDAR points (default 1) in the scan of
  /// the agent(s) named by `visible_to`; 0 = every object in range, seen or not.
  int min_points = 1;
  /// learner: ≥ min_points in the learner's own scan (the learner's GT, the default).
  /// any: ≥ min_points in at least one agent's scan (how OpenCOOD evaluates collaborative
  /// perception: the union of what the agents see).
  enum class VisibleTo { learner, any };
  VisibleTo visible_to = VisibleTo::learner;
  /// Evaluation range in the learner's sensor frame; an object counts when its BEV centre is
  /// inside (x_min <= x < x_max, y_min <= y < y_max).
  core::BevRange range;
  /// v1 evaluates the `vehicle` class only (docs/architecture.md#conventions); false keeps every
  /// class.
  bool vehicles_only = true;
};

std::string_view to_string(GroundTruthOptions::VisibleTo v);
/// "learner" or "any"; throws UsageError otherwise.
GroundTruthOptions::VisibleTo visible_to_from_string(std::string_view name);

/// One ground-truth object with what it came from.
struct GroundTruthObject {
  core::Box3D box;  // learner sensor frame, yaw in [-π, π)
  int object_id = 0;
  core::ObjectClass cls = core::ObjectClass::vehicle;
  std::string type;
  std::uint32_t learner_points = 0;  // points in the learner's own scan (0 if not recorded)
  std::uint32_t max_points = 0;      // the most points any single agent's scan put on it
};

/// Validates the options (min_points >= 0, non-empty range); throws ConfigError naming the field.
void validate(const GroundTruthOptions& options);

/// The frame's ground-truth objects for its learner (agents[0]), in the order of frame.objects.
/// Boxes are moved from world to the learner's sensor frame with
/// T_sensor_from_world = learner().T_world_from_sensor.inverse().
/// Throws DataError (path "<sequence>/<index>") for a frame without agents or an object whose
/// points_per_agent is neither empty nor one count per agent.
std::vector<GroundTruthObject> learner_ground_truth_objects(const core::Frame& frame,
                                                            const GroundTruthOptions& options);

/// The boxes of learner_ground_truth_objects.
std::vector<core::Box3D> learner_ground_truth(const core::Frame& frame,
                                              const GroundTruthOptions& options);

}  // namespace lde::eval
