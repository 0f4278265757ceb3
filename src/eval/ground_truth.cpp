#include "lde/eval/ground_truth.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "lde/core/error.hpp"

namespace lde::eval {

std::string_view to_string(GroundTruthOptions::VisibleTo v) {
  return v == GroundTruthOptions::VisibleTo::learner ? "learner" : "any";
}

GroundTruthOptions::VisibleTo visible_to_from_string(std::string_view name) {
  if (name == "learner") return GroundTruthOptions::VisibleTo::learner;
  if (name == "any") return GroundTruthOptions::VisibleTo::any;
  throw UsageError("unknown visibility rule '" + std::string(name) + "' (learner, any)");
}

void validate(const GroundTruthOptions& options) {
  if (options.min_points < 0) {
    throw ConfigError(
        "", "min_points",
        "must be >= 0 (0 = all objects in range), got " + std::to_string(options.min_points));
  }
  const auto& r = options.range;
  if (!(r.x_min < r.x_max) || !(r.y_min < r.y_max)) {
    throw ConfigError("", "range", "empty or NaN BEV range");
  }
}

std::vector<GroundTruthObject> learner_ground_truth_objects(const core::Frame& frame,
                                                            const GroundTruthOptions& options) {
  validate(options);
  const std::string where = frame.sequence + "/" + std::to_string(frame.index);
  if (frame.agents.empty()) throw DataError(where, "agents", "frame has no agents (no learner)");
  const Eigen::Isometry3d T_sensor_from_world = frame.learner().T_world_from_sensor.inverse();
  const std::size_t n_agents = frame.agents.size();
  const auto k = static_cast<std::uint32_t>(options.min_points);

  std::vector<GroundTruthObject> out;
  for (std::size_t i = 0; i < frame.objects.size(); ++i) {
    const core::Object& o = frame.objects[i];
    const auto& counts = o.points_per_agent;
    if (!counts.empty() && counts.size() != n_agents) {
      throw DataError(
          where, "objects[" + std::to_string(i) + "].points_per_agent",
          std::to_string(counts.size()) + " counts for " + std::to_string(n_agents) + " agents");
    }
    if (options.vehicles_only && o.cls != core::ObjectClass::vehicle) continue;
    const std::uint32_t learner_pts = frame.learner_points(o);
    const std::uint32_t max_pts =
        counts.empty() ? 0 : *std::max_element(counts.begin(), counts.end());
    const std::uint32_t pts =
        options.visible_to == GroundTruthOptions::VisibleTo::learner ? learner_pts : max_pts;
    if (pts < k) continue;
    const core::Box3D box = o.box_world.transformed(T_sensor_from_world);
    if (!options.range.contains(box.x, box.y)) continue;
    out.push_back({box, o.id, o.cls, o.type, learner_pts, max_pts});
  }
  return out;
}

std::vector<core::Box3D> learner_ground_truth(const core::Frame& frame,
                                              const GroundTruthOptions& options) {
  std::vector<core::Box3D> out;
  for (auto& g : learner_ground_truth_objects(frame, options)) out.push_back(g.box);
  return out;
}

}  // namespace lde::eval
