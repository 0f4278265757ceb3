#pragma once
// The options schema (core/options.hpp) in JSON: strict from_json and the canonical to_json.
// Header-only: nlohmann-json is header-only and every module links it (CMakeLists.txt), so
// labels, comm and data can read their options without depending on io.
//
//   labels::CpdOptions o;
//   opt::from_json(j, o, "configs/cpd.json", "cpd");  // ConfigError "configs/cpd.json: cpd.fit.x:
//   ..." nlohmann::ordered_json canonical = opt::to_json(o);  // fields in declaration order

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>

#include "lde/core/options.hpp"

namespace lde::opt {

/// A parsed JSON document as a Value (typed; no lines).
template <class Json>
[[nodiscard]] Value value_from_json(const Json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::boolean:
      return Value::boolean(j.template get<bool>());
    case nlohmann::json::value_t::number_integer:
      return Value::integer(j.template get<std::int64_t>());
    case nlohmann::json::value_t::number_unsigned:
      return Value::uinteger(j.template get<std::uint64_t>());
    case nlohmann::json::value_t::number_float:
      return Value::real(j.template get<double>());
    case nlohmann::json::value_t::string:
      return Value::string(j.template get<std::string>());
    case nlohmann::json::value_t::array: {
      Value v = Value::list();
      for (const auto& e : j) v.items.push_back(value_from_json(e));
      return v;
    }
    case nlohmann::json::value_t::object: {
      Value v = Value::map();
      for (const auto& [k, e] : j.items()) v.entries.emplace_back(k, value_from_json(e));
      return v;
    }
    default:
      return Value{};  // null, binary, discarded
  }
}

/// A Value as JSON. JSON has no infinity: ±inf is written as the string "inf" / "-inf", which
/// from_json reads back for fields that allow it.
[[nodiscard]] inline nlohmann::ordered_json value_to_json(const Value& v) {
  using J = nlohmann::ordered_json;
  switch (v.type) {
    case Value::Type::null:
      return nullptr;
    case Value::Type::boolean:
      return v.b;
    case Value::Type::integer:
      return v.i;
    case Value::Type::uinteger:
      return v.u;
    case Value::Type::real:
      if (std::isinf(v.d)) return v.d > 0 ? "inf" : "-inf";
      return v.d;
    case Value::Type::string:
    case Value::Type::text:
      return v.s;
    case Value::Type::list: {
      J out = J::array();
      for (const auto& e : v.items) out.push_back(value_to_json(e));
      return out;
    }
    case Value::Type::map: {
      J out = J::object();
      for (const auto& [k, e] : v.entries) out[k] = value_to_json(e);
      return out;
    }
  }
  return nullptr;
}

/// Reads JSON `j` into `out`: unknown keys, wrong types and bounds throw ConfigError (or
/// DataError) naming `source` and the key path under `path`; absent keys keep `out`'s values.
template <Described T, class Json>
void from_json(const Json& j, T& out, const std::string& source, const std::string& path = "",
               ErrorKind kind = ErrorKind::config) {
  read(value_from_json(j), out, source, path, kind);
}

/// The canonical JSON of `o`: every field in declaration order (what stage keys hash).
template <Described T>
[[nodiscard]] nlohmann::ordered_json to_json(const T& o) {
  return value_to_json(write(o));
}

}  // namespace lde::opt
