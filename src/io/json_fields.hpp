#pragma once
// Private to io: typed access to a parsed JSON document that names the file and the JSON path of
// the offending field in every error (`frames[3].boxes[0].yaw`).

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "lde/core/error.hpp"

namespace lde::io::detail {

class JsonField {
 public:
  JsonField(const nlohmann::json& j, const std::string& file, std::string path)
      : j_(&j), file_(&file), path_(std::move(path)) {}

  const nlohmann::json& raw() const { return *j_; }
  const std::string& path() const { return path_; }
  const std::string& file() const { return *file_; }

  [[noreturn]] void fail(const std::string& reason) const {
    throw DataError(*file_, path_, reason);
  }

  /// A required member of an object.
  JsonField at(const std::string& key) const {
    require_object();
    auto it = j_->find(key);
    if (it == j_->end()) throw DataError(*file_, child(key), "missing required field");
    return {*it, *file_, child(key)};
  }
  std::optional<JsonField> find(const std::string& key) const {
    require_object();
    auto it = j_->find(key);
    if (it == j_->end() || it->is_null()) return std::nullopt;
    return JsonField{*it, *file_, child(key)};
  }
  bool has(const std::string& key) const { return find(key).has_value(); }

  /// Element i of an array.
  JsonField operator[](std::size_t i) const {
    return {(*j_)[i], *file_, path_ + "[" + std::to_string(i) + "]"};
  }
  std::size_t array_size() const {
    if (!j_->is_array()) fail("expected an array, got " + type_name());
    return j_->size();
  }
  void require_object() const {
    if (!j_->is_object()) fail("expected an object, got " + type_name());
  }

  /// A finite number.
  double number() const {
    if (!j_->is_number()) fail("expected a number, got " + type_name());
    const double v = j_->get<double>();
    if (!std::isfinite(v)) fail("not a finite number");
    return v;
  }
  double number_at_least(double lo) const {
    const double v = number();
    if (v < lo) fail("must be >= " + format_number(lo) + ", got " + format_number(v));
    return v;
  }
  /// A finite number in [lo, hi].
  double number_in(double lo, double hi) const {
    const double v = number();
    if (v < lo || v > hi)
      fail("must be in [" + format_number(lo) + ", " + format_number(hi) + "], got " + format_number(v));
    return v;
  }
  /// An integer in [lo, hi].
  std::int64_t integer(std::int64_t lo = std::numeric_limits<std::int64_t>::min(),
                       std::int64_t hi = std::numeric_limits<std::int64_t>::max()) const {
    std::int64_t v = 0;
    if (j_->is_number_integer()) {
      if (j_->is_number_unsigned() &&
          j_->get<std::uint64_t>() >
              static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) {
        fail("integer out of range");
      }
      v = j_->get<std::int64_t>();
    } else {
      fail("expected an integer, got " + type_name());
    }
    if (v < lo || v > hi) {
      fail("must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
           std::to_string(v));
    }
    return v;
  }
  std::string str() const {
    if (!j_->is_string()) fail("expected a string, got " + type_name());
    return j_->get<std::string>();
  }
  bool boolean() const {
    if (!j_->is_boolean()) fail("expected true or false, got " + type_name());
    return j_->get<bool>();
  }

 private:
  std::string child(const std::string& key) const {
    return path_.empty() ? key : path_ + "." + key;
  }
  std::string type_name() const { return j_->type_name(); }
  static std::string format_number(double v) {
    nlohmann::json j = v;
    return j.dump();
  }

  const nlohmann::json* j_;
  const std::string* file_;
  std::string path_;
};

/// A JSON object written one top-level key per line and, for the keys named in `row_arrays`
/// (arrays of objects), one element per line: readable and diff-friendly, but compact.
inline std::string dump_rows(const nlohmann::ordered_json& top,
                             std::initializer_list<const char*> row_arrays) {
  std::string out = "{";
  bool first = true;
  for (const auto& item : top.items()) {
    // Not a structured binding: clang 14 (the fuzz build) cannot capture one in the lambda below.
    const std::string& k = item.key();
    const auto& v = item.value();
    out += first ? "\n " : ",\n ";
    first = false;
    out += nlohmann::json(k).dump() + ": ";
    const bool rows =
        v.is_array() && !v.empty() &&
        std::any_of(row_arrays.begin(), row_arrays.end(), [&](const char* r) { return k == r; });
    if (!rows) {
      out += v.dump();
      continue;
    }
    out += "[";
    for (std::size_t i = 0; i < v.size(); ++i) out += (i ? ",\n  " : "\n  ") + v[i].dump();
    out += "\n ]";
  }
  out += "\n}\n";
  return out;
}

/// Deepest nesting of arrays and objects a document may have. nlohmann::json parses any depth,
/// but copies, compares and dumps values recursively: a label file whose provenance held 100 000
/// nested arrays overflowed the stack when read_detections copied it (scripts/malformed.sh). The
/// files LDE reads nest fewer than 10 levels.
inline constexpr int kMaxJsonDepth = 256;

/// DataError if `text` nests arrays/objects deeper than kMaxJsonDepth (brackets inside strings
/// do not count; unbalanced ones are left to the parser).
inline void check_json_depth(const std::string& text, const std::string& file) {
  int depth = 0;
  bool in_string = false, escaped = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > kMaxJsonDepth)
        throw DataError(file, "", "malformed JSON: nested deeper than " + std::to_string(kMaxJsonDepth) +
                                      " levels (at byte " + std::to_string(i) + ")");
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
}

/// Parses `text` (the contents of `file`); a syntax error is a DataError naming the byte offset.
inline nlohmann::json parse_json(const std::string& text, const std::string& file) {
  check_json_depth(text, file);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    // parse_error, and out_of_range for a number beyond double (1e400; found by fuzz_detections).
    throw DataError(file, "", std::string("malformed JSON: ") + e.what());
  }
}

}  // namespace lde::io::detail
