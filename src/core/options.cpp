#include "lde/core/options.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>

#include "lde/core/error.hpp"

namespace lde::opt {

// ---- Value ---------------------------------------------------------------------------------

Value Value::boolean(bool v) {
  Value x;
  x.type = Type::boolean;
  x.b = v;
  return x;
}
Value Value::integer(std::int64_t v) {
  Value x;
  x.type = Type::integer;
  x.i = v;
  return x;
}
Value Value::uinteger(std::uint64_t v) {
  Value x;
  x.type = Type::uinteger;
  x.u = v;
  return x;
}
Value Value::real(double v) {
  Value x;
  x.type = Type::real;
  x.d = v;
  return x;
}
Value Value::string(std::string v) {
  Value x;
  x.type = Type::string;
  x.s = std::move(v);
  return x;
}
Value Value::text(std::string v, int line) {
  Value x;
  x.type = Type::text;
  x.s = std::move(v);
  x.line = line;
  return x;
}
Value Value::list() {
  Value x;
  x.type = Type::list;
  return x;
}
Value Value::map() {
  Value x;
  x.type = Type::map;
  return x;
}

const Value* Value::find(std::string_view key) const {
  for (const auto& [k, v] : entries) {
    if (k == key) return &v;
  }
  return nullptr;
}

bool Value::operator==(const Value& o) const {
  if (type != o.type) return false;
  switch (type) {
    case Type::null:
      return true;
    case Type::boolean:
      return b == o.b;
    case Type::integer:
      return i == o.i;
    case Type::uinteger:
      return u == o.u;
    case Type::real:
      return d == o.d || (std::isnan(d) && std::isnan(o.d));
    case Type::string:
    case Type::text:
      return s == o.s;
    case Type::list:
      return items == o.items;
    case Type::map:
      return entries == o.entries;
  }
  return false;
}

// ---- Where ---------------------------------------------------------------------------------

Where Where::key(std::string_view k) const {
  return {source, path.empty() ? std::string(k) : fmt::format("{}.{}", path, k), kind};
}

Where Where::index(std::size_t i) const { return {source, fmt::format("{}[{}]", path, i), kind}; }

void Where::fail(const std::string& reason, int line) const {
  const std::string key = path.empty() ? "<root>" : path;
  const std::string why = line > 0 ? fmt::format("{} (line {})", reason, line) : reason;
  if (kind == ErrorKind::data) throw DataError(source, key, why);
  throw ConfigError(source, key, why);
}

// ---- Bounds, Schema ------------------------------------------------------------------------

namespace {

std::string number(double v) {
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  return fmt::format("{}", v);
}

std::string join(const std::vector<std::string>& names, std::string_view sep = ", ") {
  std::string out;
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out.append(sep);
    out.append(names[i]);
  }
  return out;
}

}  // namespace

std::string Bounds::describe() const {
  std::vector<std::string> parts;
  if (lo && hi) {
    parts.push_back(fmt::format("in {}{}, {}{}", lo_open ? "(" : "[", number(*lo), number(*hi),
                                hi_open ? ")" : "]"));
  } else if (lo) {
    parts.push_back(fmt::format("{} {}", lo_open ? ">" : ">=", number(*lo)));
  } else if (hi) {
    parts.push_back(fmt::format("{} {}", hi_open ? "<" : "<=", number(*hi)));
  }
  if (!names.empty()) parts.push_back("one of: " + join(names));
  if (min_size && max_size && *min_size == *max_size) {
    parts.push_back(fmt::format("{} values", *min_size));
  } else {
    if (min_size) parts.push_back(fmt::format("at least {} values", *min_size));
    if (max_size) parts.push_back(fmt::format("at most {} values", *max_size));
  }
  return join(parts, "; ");
}

const Field* Schema::find(std::string_view key) const {
  for (const auto& f : fields) {
    if (f.key == key) return &f;
  }
  return nullptr;
}

std::string Schema::keys() const {
  std::vector<std::string> k;
  for (const auto& f : fields) k.push_back(f.key);
  return join(k);
}

// ---- scalars -------------------------------------------------------------------------------

namespace detail {
namespace {

// What a value that failed its type check was, for the message.
std::string got(const Value& v) {
  switch (v.type) {
    case Value::Type::null:
      return "got nothing (null)";
    case Value::Type::boolean:
      return v.b ? "got true" : "got false";
    case Value::Type::integer:
      return fmt::format("got {}", v.i);
    case Value::Type::uinteger:
      return fmt::format("got {}", v.u);
    case Value::Type::real:
      return "got " + number(v.d);
    case Value::Type::string:
    case Value::Type::text:
      return fmt::format("got '{}'", v.s);
    case Value::Type::list:
      return "got a list";
    case Value::Type::map:
      return "got a map";
  }
  return "";
}

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// Text of a number: decimal / exponent notation, an optional leading '+', and the infinities
// and NaNs YAML and people write (inf, .inf, -Infinity, nan, .NaN).
std::optional<double> parse_real(std::string_view s) {
  const std::string l = lower(s);
  std::string_view t = l;
  double sign = 1.0;
  if (!t.empty() && (t[0] == '+' || t[0] == '-')) {
    sign = t[0] == '-' ? -1.0 : 1.0;
    t.remove_prefix(1);
  }
  if (t == "inf" || t == ".inf" || t == "infinity") return sign * HUGE_VAL;
  if (t == "nan" || t == ".nan") return std::nan("");
  if (t.empty() || t[0] == '+' || t[0] == '-') return std::nullopt;
  double v = 0.0;
  const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  if (ec != std::errc() || end != t.data() + t.size()) return std::nullopt;
  return sign * v;
}

void check_bounds(double v, const Bounds& b, const Where& w, int line, const std::string& shown) {
  const bool below = b.lo && (b.lo_open ? !(v > *b.lo) : !(v >= *b.lo));
  const bool above = b.hi && (b.hi_open ? !(v < *b.hi) : !(v <= *b.hi));
  if (below || above) {
    Bounds numeric = b;
    numeric.names.clear();
    numeric.min_size.reset();
    numeric.max_size.reset();
    w.fail(fmt::format("must be {}, got {}", numeric.describe(), shown), line);
  }
}

}  // namespace

bool read_bool(const Value& v, const Where& w) {
  if (v.type == Value::Type::boolean) return v.b;
  if (v.type == Value::Type::text) {
    const std::string l = lower(v.s);
    if (l == "true" || l == "yes" || l == "on") return true;
    if (l == "false" || l == "no" || l == "off") return false;
  }
  w.fail("must be true or false, " + got(v), v.line);
}

std::int64_t read_int(const Value& v, const Bounds& b, const Where& w, std::int64_t lo,
                      std::int64_t hi) {
  std::int64_t x = 0;
  bool too_large = false;
  if (v.type == Value::Type::integer) {
    x = v.i;
  } else if (v.type == Value::Type::uinteger) {
    too_large = v.u > static_cast<std::uint64_t>(hi);
    x = too_large ? hi : static_cast<std::int64_t>(v.u);
  } else if (v.type == Value::Type::text) {
    std::string_view t = v.s;
    if (t.size() > 1 && t[0] == '+') t.remove_prefix(1);
    const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), x);
    if (ec == std::errc::result_out_of_range) {
      too_large = true;
    } else if (ec != std::errc() || end != t.data() + t.size()) {
      w.fail("must be an integer, " + got(v), v.line);
    }
  } else {
    w.fail("must be an integer, " + got(v), v.line);
  }
  if (too_large || x < lo || x > hi) {
    w.fail(fmt::format("must be an integer in [{}, {}], {}", lo, hi, got(v)), v.line);
  }
  check_bounds(static_cast<double>(x), b, w, v.line, std::to_string(x));
  return x;
}

std::uint64_t read_uint(const Value& v, const Bounds& b, const Where& w, std::uint64_t hi) {
  std::uint64_t x = 0;
  bool negative = false, too_large = false;
  if (v.type == Value::Type::uinteger) {
    x = v.u;
  } else if (v.type == Value::Type::integer) {
    negative = v.i < 0;
    x = static_cast<std::uint64_t>(v.i);
  } else if (v.type == Value::Type::text) {
    std::string_view t = v.s;
    if (t.size() > 1 && t[0] == '+') t.remove_prefix(1);
    negative = !t.empty() && t[0] == '-';
    if (!negative) {
      const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), x);
      if (ec == std::errc::result_out_of_range) {
        too_large = true;
      } else if (ec != std::errc() || end != t.data() + t.size()) {
        w.fail("must be an integer >= 0, " + got(v), v.line);
      }
    } else {
      std::int64_t s = 0;
      const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), s);
      if (ec != std::errc::result_out_of_range && (ec != std::errc() || end != t.data() + t.size()))
        w.fail("must be an integer >= 0, " + got(v), v.line);
    }
  } else {
    w.fail("must be an integer >= 0, " + got(v), v.line);
  }
  if (negative) w.fail("must be an integer >= 0, " + got(v), v.line);
  if (too_large || x > hi)
    w.fail(fmt::format("must be an integer in [0, {}], {}", hi, got(v)), v.line);
  check_bounds(static_cast<double>(x), b, w, v.line, std::to_string(x));
  return x;
}

double read_real(const Value& v, const Bounds& b, const Where& w, double max_abs) {
  double x = 0.0;
  switch (v.type) {
    case Value::Type::integer:
      x = static_cast<double>(v.i);
      break;
    case Value::Type::uinteger:
      x = static_cast<double>(v.u);
      break;
    case Value::Type::real:
      x = v.d;
      break;
    case Value::Type::string:  // JSON has no inf: to_json writes it as "inf"
    case Value::Type::text: {
      const auto p = parse_real(v.s);
      if (!p) w.fail("must be a number, " + got(v), v.line);
      x = *p;
      break;
    }
    default:
      w.fail("must be a number, " + got(v), v.line);
  }
  if (std::isnan(x)) w.fail("must be a number, got nan", v.line);
  if (std::isinf(x) && !b.allow_inf) w.fail("must be finite, got " + number(x), v.line);
  if (std::isfinite(x) && std::fabs(x) > max_abs)
    w.fail(fmt::format("must be within ±{}, got {}", max_abs, number(x)), v.line);
  check_bounds(x, b, w, v.line, number(x));
  return x;
}

std::string read_string(const Value& v, const Bounds& b, const Where& w) {
  if (v.type != Value::Type::string && v.type != Value::Type::text)
    w.fail("must be a string, " + got(v), v.line);
  if (!b.names.empty() && std::find(b.names.begin(), b.names.end(), v.s) == b.names.end())
    w.fail(fmt::format("must be one of: {}; {}", join(b.names), got(v)), v.line);
  return v.s;
}

std::size_t read_name(const Value& v, const std::vector<std::string_view>& names, const Where& w) {
  std::vector<std::string> all(names.begin(), names.end());
  if (v.type == Value::Type::string || v.type == Value::Type::text) {
    for (std::size_t k = 0; k < names.size(); ++k) {
      if (names[k] == v.s) return k;
    }
  }
  w.fail(fmt::format("must be one of: {}; {}", join(all), got(v)), v.line);
}

void require_list(const Value& v, const Bounds& b, const Where& w,
                  std::optional<std::size_t> exact) {
  if (v.type != Value::Type::list) {
    w.fail(exact ? fmt::format("must be a list of {} values, {}", *exact, got(v))
                 : "must be a list, " + got(v),
           v.line);
  }
  const std::size_t n = v.items.size();
  if (exact && n != *exact) w.fail(fmt::format("must have {} values, got {}", *exact, n), v.line);
  if (b.min_size && n < *b.min_size)
    w.fail(fmt::format("needs at least {} values, got {}", *b.min_size, n), v.line);
  if (b.max_size && n > *b.max_size)
    w.fail(fmt::format("takes at most {} values, got {}", *b.max_size, n), v.line);
}

}  // namespace detail

// ---- objects -------------------------------------------------------------------------------

namespace {

void read_field(const Field& f, void* object, const Value& v, const Where& w) {
  if (f.nested) {
    read_object(*f.nested, f.member(object), v, w);
  } else {
    f.set(object, v, f.bounds, w);
  }
}

// The line of the entry a violation's key starts with ("eps.eps_min" -> "eps").
int line_of(const Value& v, const std::string& key) {
  const std::string head = key.substr(0, key.find_first_of(".["));
  if (const Value* e = v.find(head); e && e->line > 0) return e->line;
  return v.line;
}

}  // namespace

void read_object(const Schema& schema, void* object, const Value& v, const Where& w) {
  if (schema.as_list) {
    std::vector<std::string> keys;
    for (const auto& f : schema.fields) keys.push_back(f.key);
    if (v.type != Value::Type::list || v.items.size() != schema.fields.size())
      w.fail(fmt::format("must be [{}]", join(keys)), v.line);
    for (std::size_t i = 0; i < schema.fields.size(); ++i)
      read_field(schema.fields[i], object, v.items[i], w.index(i));
  } else {
    if (v.type != Value::Type::map) w.fail("must be a map, " + detail::got(v), v.line);
    for (std::size_t k = 0; k < v.entries.size(); ++k) {
      const auto& [key, value] = v.entries[k];
      // YAML maps may repeat a key; which one wins would be the reader's accident.
      for (std::size_t p = 0; p < k; ++p) {
        if (v.entries[p].first == key) {
          w.key(key).fail(
              v.entries[p].second.line > 0
                  ? fmt::format("repeated key (first on line {})", v.entries[p].second.line)
                  : "repeated key",
              value.line);
        }
      }
      const Field* f = schema.find(key);
      if (!f)
        w.key(key).fail(fmt::format("unknown key (known here: {})", schema.keys()), value.line);
      read_field(*f, object, value, w.key(key));
    }
  }
  for (const auto& check : schema.checks) {
    if (const auto bad = check(object)) w.key(bad->key).fail(bad->reason, line_of(v, bad->key));
  }
}

Value write_object(const Schema& schema, const void* object) {
  Value out = schema.as_list ? Value::list() : Value::map();
  for (const auto& f : schema.fields) {
    Value x = f.get(object);
    if (schema.as_list) {
      out.items.push_back(std::move(x));
      continue;
    }
    if (x.type == Value::Type::null) {
      const Value* d = schema.defaults.find(f.key);
      if (!d || d->type == Value::Type::null) continue;  // nothing held, nothing by default
    }
    out.entries.emplace_back(f.key, std::move(x));
  }
  return out;
}

std::string to_text(const Value& v) {
  switch (v.type) {
    case Value::Type::null:
      return "none";
    case Value::Type::boolean:
      return v.b ? "true" : "false";
    case Value::Type::integer:
      return std::to_string(v.i);
    case Value::Type::uinteger:
      return std::to_string(v.u);
    case Value::Type::real:
      return number(v.d);
    case Value::Type::string:
    case Value::Type::text:
      return v.s;
    case Value::Type::list: {
      std::vector<std::string> parts;
      for (const auto& e : v.items) parts.push_back(to_text(e));
      return fmt::format("[{}]", join(parts));  // not "[" + ...: GCC 12 -Wrestrict false positive
    }
    case Value::Type::map: {
      std::vector<std::string> parts;
      for (const auto& [k, e] : v.entries) parts.push_back(k + ": " + to_text(e));
      return fmt::format("{{{}}}", join(parts));
    }
  }
  return "";
}

}  // namespace lde::opt
