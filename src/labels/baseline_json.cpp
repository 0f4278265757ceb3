#include "lde/labels/baseline_json.hpp"

#include "lde/core/error.hpp"
#include "lde/core/options_json.hpp"
#include "lde/labels/options.hpp"

namespace lde::labels {

namespace {

using nlohmann::json;
using nlohmann::ordered_json;

// The schema (labels/options.hpp) reads the keys under `prefix` ("cpd.cluster.radius_m"); what
// validate() checks beyond the field bounds is named with the file too.
template <class Options>
Options read_options(const json& j, const std::string& source, const char* prefix) {
  Options o;
  if (!j.is_null()) opt::from_json(j, o, source, prefix);
  try {
    validate(o);
  } catch (const ConfigError& e) {
    std::string reason = e.what();
    const std::string head = e.key() + ": ";
    if (reason.rfind(head, 0) == 0) reason = reason.substr(head.size());
    throw ConfigError(source, e.key(), reason);
  }
  return o;
}

}  // namespace

std::string_view to_string(AgentWeighting w) {
  for (const auto& [value, name] : enum_names(w)) {
    if (value == w) return name;
  }
  return "?";
}

AgentWeighting agent_weighting_from_string(std::string_view name) {
  const auto& field = *opt::schema_of<DotaOptions>().find("weighting");
  DotaOptions o;
  field.set(&o, opt::Value::string(std::string(name)), field.bounds, {"", "dota.weighting"});
  return o.weighting;
}

ordered_json to_json(const StatNormOptions& o) { return opt::to_json(o); }
ordered_json to_json(const CpdOptions& o) { return opt::to_json(o); }
ordered_json to_json(const DotaOptions& o) { return opt::to_json(o); }

StatNormOptions stat_norm_options_from_json(const json& j, const std::string& source) {
  return read_options<StatNormOptions>(j, source, "sn");
}

CpdOptions cpd_options_from_json(const json& j, const std::string& source) {
  return read_options<CpdOptions>(j, source, "cpd");
}

DotaOptions dota_options_from_json(const json& j, const std::string& source) {
  return read_options<DotaOptions>(j, source, "dota");
}

}  // namespace lde::labels
