#pragma once
// The options schema (core/options.hpp) in YAML (yaml-cpp): strict from_yaml, whose errors name
// the file, the key path and the line, and to_yaml.
//
//   nn::DetectorConfig c;
//   opt::from_yaml_text(text, c, "configs/profiles/quick.yaml");
//   // ConfigError "configs/profiles/quick.yaml: pillar.voxel_size_m: must be > 0, got -0.4 (line
//   3)" std::string y = opt::to_yaml(c);  // block maps, lists in flow style, 17 significant digits

#include <yaml-cpp/yaml.h>

#include <string>

#include "lde/core/options.hpp"

namespace lde::opt {

/// A YAML node as a Value: scalars stay text (the field parses them), with their 1-based line.
/// A key that is not a plain scalar throws through `where`.
[[nodiscard]] inline Value value_from_yaml(const YAML::Node& n, const Where& where) {
  const int line = n.Mark().line >= 0 ? n.Mark().line + 1 : 0;
  Value v;
  switch (n.Type()) {
    case YAML::NodeType::Scalar:
      return Value::text(n.Scalar(), line);
    case YAML::NodeType::Sequence: {
      v = Value::list();
      std::size_t i = 0;
      for (const auto& e : n) v.items.push_back(value_from_yaml(e, where.index(i++)));
      break;
    }
    case YAML::NodeType::Map: {
      v = Value::map();
      for (const auto& kv : n) {
        const int key_line = kv.first.Mark().line >= 0 ? kv.first.Mark().line + 1 : line;
        // A complex key (`? {a: 1}: 2`) has no name.
        if (!kv.first.IsScalar()) where.key("?").fail("a key must be a plain name", key_line);
        const std::string key = kv.first.Scalar();
        Value e = value_from_yaml(kv.second, where.key(key));
        e.line = key_line;  // errors about an entry point at its key
        v.entries.emplace_back(key, std::move(e));
      }
      break;
    }
    default:
      break;  // null, undefined
  }
  v.line = line;
  return v;
}

/// Emits a Value: maps as block maps, lists in flow style ([1, 2]).
inline void emit_yaml(YAML::Emitter& e, const Value& v) {
  switch (v.type) {
    case Value::Type::null:
      e << YAML::Null;
      break;
    case Value::Type::boolean:
      e << v.b;
      break;
    case Value::Type::integer:
      e << static_cast<long long>(v.i);
      break;
    case Value::Type::uinteger:
      e << static_cast<unsigned long long>(v.u);
      break;
    case Value::Type::real:
      e << v.d;
      break;
    case Value::Type::string:
    case Value::Type::text:
      e << v.s;
      break;
    case Value::Type::list:
      e << YAML::Flow << YAML::BeginSeq;
      for (const auto& x : v.items) emit_yaml(e, x);
      e << YAML::EndSeq;
      break;
    case Value::Type::map:
      e << YAML::BeginMap;
      for (const auto& [k, x] : v.entries) {
        e << YAML::Key << k << YAML::Value;
        emit_yaml(e, x);
      }
      e << YAML::EndMap;
      break;
  }
}

/// Reads the YAML node `n` into `out` (absent keys keep `out`'s values); errors name `source`,
/// the key path under `path` and the line.
template <Described T>
void from_yaml(const YAML::Node& n, T& out, const std::string& source, const std::string& path = "",
               ErrorKind kind = ErrorKind::config) {
  const Where where{source, path, kind};
  read(value_from_yaml(n, where), out, source, path, kind);
}

/// Parses YAML text and reads it into `out`; a syntax error throws naming `source` and the line.
/// An empty document leaves `out` as it is.
template <Described T>
void from_yaml_text(const std::string& text, T& out, const std::string& source,
                    const std::string& path = "", ErrorKind kind = ErrorKind::config) {
  YAML::Node root;
  const Where where{source, path, kind};
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    where.fail("not valid YAML: " + e.msg, e.mark.line >= 0 ? e.mark.line + 1 : 0);
  }
  if (root.IsNull()) return;
  from_yaml(root, out, source, path, kind);
}

/// `o` as YAML, fields in declaration order, doubles with 17 significant digits (round trip),
/// ending in a newline.
template <Described T>
[[nodiscard]] std::string to_yaml(const T& o) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  emit_yaml(e, write(o));
  return std::string(e.c_str()) + "\n";
}

}  // namespace lde::opt
