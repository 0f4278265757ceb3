#include "lde/core/frame.hpp"

#include "lde/core/dataset.hpp"
#include "lde/core/error.hpp"

namespace lde::core {

std::vector<double> LidarSpec::uniform_angles(int beams, double top_deg, double bottom_deg) {
  std::vector<double> out(beams);
  for (int i = 0; i < beams; ++i)
    out[i] = beams == 1 ? top_deg : top_deg + (bottom_deg - top_deg) * i / (beams - 1);
  return out;
}

std::string_view to_string(AgentKind kind) {
  return kind == AgentKind::vehicle ? "vehicle" : "infrastructure";
}

AgentKind agent_kind_from_string(std::string_view name) {
  if (name == "vehicle") return AgentKind::vehicle;
  if (name == "infrastructure") return AgentKind::infrastructure;
  throw Error("unknown agent kind '" + std::string(name) + "' (vehicle, infrastructure)");
}

std::string_view to_string(ObjectClass cls) {
  switch (cls) {
    case ObjectClass::vehicle: return "vehicle";
    case ObjectClass::pedestrian: return "pedestrian";
    case ObjectClass::cyclist: return "cyclist";
  }
  return "vehicle";
}

ObjectClass object_class_from_string(std::string_view name) {
  if (name == "vehicle") return ObjectClass::vehicle;
  if (name == "pedestrian") return ObjectClass::pedestrian;
  if (name == "cyclist") return ObjectClass::cyclist;
  throw Error("unknown object class '" + std::string(name) + "' (vehicle, pedestrian, cyclist)");
}

std::vector<std::size_t> Dataset::split(const std::string& name) const {
  if (name == "all") {
    std::vector<std::size_t> all(size());
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = i;
    return all;
  }
  return split_indices(name == "adaptation" ? std::string("train") : name);
}

std::vector<std::string> split_of_sequences(std::size_t n) {
  std::vector<std::string> out(n, "train");
  if (n < 3) {
    if (n == 2) out[1] = "test";
    return out;
  }
  // Every block of 10: positions 8 → val, 9 → test. Short tails still get one of each when the
  // whole dataset is smaller than 10, so that every split exists.
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t r = i % 10;
    if (r == 8) out[i] = "val";
    if (r == 9) out[i] = "test";
  }
  if (n < 10) {
    out[n - 2] = "val";
    out[n - 1] = "test";
  }
  return out;
}

}  // namespace lde::core
