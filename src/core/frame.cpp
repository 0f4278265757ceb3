#include "lde/core/frame.hpp"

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

}  // namespace lde::core
