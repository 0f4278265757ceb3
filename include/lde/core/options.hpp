#pragma once
// One options schema: a per-struct field list (key, member, help with unit and source, bounds)
// from which every reader and writer is built — JSON (core/options_json.hpp), YAML
// (io/options_yaml.hpp), command-line flags (apps/lde/options_cli.hpp) and the canonical
// `to_json` that stage keys hash. The default of a field is the struct's in-class default (T{}),
// so it is written once. Declaring a struct's fields is one function found by ADL, beside the
// struct:
//
//   struct ChannelOptions { double bandwidth_hz = 20e6;  // B, paper §V-A
//                           std::uint64_t seed = 0; ... };
//   void describe(lde::opt::Fields<ChannelOptions>& f) {
//     f("bandwidth_hz", &ChannelOptions::bandwidth_hz, "B in Hz, paper §V-A").gt(0);
//     f("seed", &ChannelOptions::seed, "fading seed (ours)");
//     f.check("eps_min", [](const ShrinkOptions& o) { return o.eps_min <= o.eps_max; },
//             "must be <= eps_max");
//   }
//
// Member types: bool, every integer type, double, float, std::string, enum class E (with
// `enum_names(E)` found by ADL), std::optional<X>, std::vector<X>, std::array<X, N>, and structs
// that have their own describe() (a sub-map `fov: {eps: {eps_max: 0.9}}`, flags
// `--fov-eps-eps-max`). Doubles must be finite unless the field says `.allow_inf()`; NaN never
// passes. Bounds of a list or optional field apply to each element / the held value.
//
// Readers are strict: an unknown key is an error listing the known keys, a value of the wrong
// type or out of bounds names the source, the full key path (`cpd.sizes.vehicle.w[1]`) and, for
// YAML, the line. An absent key keeps the value the struct already holds (its default).
// This header needs only the standard library; src/core/options.cpp holds the checking code.

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <initializer_list>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

namespace lde::opt {

/// Which lde::Error a reader throws: ConfigError for options and configs, DataError for values
/// inside data files (a label file's recorded options).
enum class ErrorKind : std::uint8_t { config, data };

/// A value as a reader sees it before it is checked against a field: what a JSON or YAML node or
/// a command-line string holds. `text` is an untyped scalar (YAML, flags) that the field parses
/// ("0.5", "inf", "true"); JSON values come typed.
struct Value {
  enum class Type : std::uint8_t {
    null,
    boolean,
    integer,
    uinteger,
    real,
    string,
    text,
    list,
    map
  };
  Type type = Type::null;
  bool b = false;
  std::int64_t i = 0;
  std::uint64_t u = 0;
  double d = 0.0;
  std::string s;                                       // string, text
  std::vector<Value> items;                            // list
  std::vector<std::pair<std::string, Value>> entries;  // map, in source order
  int line = 0;                                        // 1-based source line; 0: unknown

  static Value boolean(bool v);
  static Value integer(std::int64_t v);
  static Value uinteger(std::uint64_t v);
  static Value real(double v);
  static Value string(std::string v);
  static Value text(std::string v, int line = 0);
  static Value list();
  static Value map();

  /// The entry `key` of a map, or nullptr.
  [[nodiscard]] const Value* find(std::string_view key) const;
  bool operator==(const Value& o) const;  // type and contents; lines ignored
};

/// Where a value is being read: the source (a file; "" for flags), the full key path of the
/// value and the error kind. Every error a reader throws names these.
struct Where {
  std::string source;
  std::string path;  // "" at the top level
  ErrorKind kind = ErrorKind::config;

  [[nodiscard]] Where key(std::string_view k) const;  // path + "." + k
  [[nodiscard]] Where index(std::size_t i) const;     // path + "[i]"
  /// Throws ConfigError / DataError(source, path or "<root>", reason + " (line N)" when known).
  [[noreturn]] void fail(const std::string& reason, int line = 0) const;
};

/// What a field accepts besides its type. Numbers: inclusive or exclusive bounds; strings: a set
/// of names; lists: a size.
struct Bounds {
  std::optional<double> lo, hi;
  bool lo_open = false, hi_open = false;
  bool allow_inf = false;
  std::vector<std::string> names;
  std::optional<std::size_t> min_size, max_size;

  /// ">= 0", "in (0, 1]", "one of: greedy, random", "3 values"; "" when unbounded.
  [[nodiscard]] std::string describe() const;
};

namespace detail {
template <class X>
struct is_list : std::false_type {};
template <class X>
struct is_list<std::vector<X>> : std::true_type {};
template <class X, std::size_t N>
struct is_list<std::array<X, N>> : std::true_type {};
}  // namespace detail

/// A failed cross-field check: the key it blames (relative to the struct) and why.
struct Violation {
  std::string key;
  std::string reason;
};

struct Schema;

/// One field, type-erased over the struct (readers work on Schema + void*).
struct Field {
  std::string key, help;
  std::string type_name;  // "number", "integer", "true/false", "string", "list of numbers", ...
  Bounds bounds;
  bool is_bool = false;  // a bool or std::optional<bool> (flags --x / --no-x; unset: neither)
  bool is_list = false;  // std::vector / std::array (flags take comma-separated values)
  std::function<Value(const void* object)> get;
  std::function<void(void* object, const Value& v, const Bounds& bounds, const Where& where)> set;
  /// A nested struct field: its schema and the address of the member.
  const Schema* nested = nullptr;
  std::function<void*(void* object)> member;
};

/// The field list of one struct.
struct Schema {
  std::string type_name;
  std::vector<Field> fields;
  std::vector<std::function<std::optional<Violation>(const void* object)>> checks;
  bool as_list = false;  // serialised as a list of its fields in order ([lo, hi]), not a map
  Value defaults;        // the fields of T{}, as written by write_object

  [[nodiscard]] const Field* find(std::string_view key) const;
  /// "a, b, c": the keys, in order.
  [[nodiscard]] std::string keys() const;
};

// ---- the checking code (src/core/options.cpp) -----------------------------------------------

namespace detail {
/// Type checks and bounds of scalars; each throws through `where`.
[[nodiscard]] bool read_bool(const Value& v, const Where& where);
[[nodiscard]] std::int64_t read_int(const Value& v, const Bounds& b, const Where& where,
                                    std::int64_t lo, std::int64_t hi);
[[nodiscard]] std::uint64_t read_uint(const Value& v, const Bounds& b, const Where& where,
                                      std::uint64_t hi);
[[nodiscard]] double read_real(const Value& v, const Bounds& b, const Where& where,
                               double max_abs = std::numeric_limits<double>::max());
[[nodiscard]] std::string read_string(const Value& v, const Bounds& b, const Where& where);
/// An enum's value given its names; `names[k]` is the name of `values[k]`.
[[nodiscard]] std::size_t read_name(const Value& v, const std::vector<std::string_view>& names,
                                    const Where& where);
/// Checks that `v` is a list (size bounds of `b`); throws otherwise.
void require_list(const Value& v, const Bounds& b, const Where& where,
                  std::optional<std::size_t> exact = std::nullopt);
}  // namespace detail

/// Reads a map (or, for an as_list schema, a list) into the struct at `object`: unknown keys,
/// wrong types and bounds throw through `where`; absent keys keep their value; the schema's
/// checks run last.
void read_object(const Schema& schema, void* object, const Value& v, const Where& where);
/// The struct's fields as a map (or list), in field order. A std::optional that holds nothing is
/// left out when its default holds nothing too.
[[nodiscard]] Value write_object(const Schema& schema, const void* object);
/// "300", "inf", "true", "greedy", "[9, 7, 5]": a value as flags and help text show it.
[[nodiscard]] std::string to_text(const Value& v);

// ---- member types --------------------------------------------------------------------------

template <class T>
class Fields;

/// A struct with a field list: `describe(Fields<T>&)` found by ADL.
template <class T>
concept Described = std::is_class_v<T> && requires(Fields<T>& f) {
  describe(f);
};

/// An enum with names: `enum_names(E)` found by ADL, returning pairs (value, name), e.g.
///   constexpr std::array<std::pair<AgentWeighting, std::string_view>, 3>
///   enum_names(AgentWeighting) { return {{{AgentWeighting::distance, "distance"}, ...}}; }
template <class E>
concept NamedEnum = std::is_enum_v<E> && requires(E e) {
  enum_names(e);
};

template <class T>
const Schema& schema_of();

/// How a member type reads, writes and names itself.
template <class X>
struct Codec;

template <>
struct Codec<bool> {
  static std::string type_name() { return "true/false"; }
  static Value write(bool x) { return Value::boolean(x); }
  static bool read(const Value& v, const Bounds&, const Where& w) {
    return detail::read_bool(v, w);
  }
};

template <class X>
requires(std::is_integral_v<X> && !std::is_same_v<X, bool>) struct Codec<X> {
  static std::string type_name() { return std::is_signed_v<X> ? "integer" : "integer >= 0"; }
  static Value write(X x) {
    if constexpr (std::is_signed_v<X>)
      return Value::integer(static_cast<std::int64_t>(x));
    else
      return Value::uinteger(static_cast<std::uint64_t>(x));
  }
  static X read(const Value& v, const Bounds& b, const Where& w) {
    if constexpr (std::is_signed_v<X>) {
      return static_cast<X>(
          detail::read_int(v, b, w, std::numeric_limits<X>::min(), std::numeric_limits<X>::max()));
    } else {
      return static_cast<X>(detail::read_uint(v, b, w, std::numeric_limits<X>::max()));
    }
  }
};

template <class X>
requires std::is_floating_point_v<X>
struct Codec<X> {
  static std::string type_name() { return "number"; }
  static Value write(X x) { return Value::real(static_cast<double>(x)); }
  static X read(const Value& v, const Bounds& b, const Where& w) {
    return static_cast<X>(
        detail::read_real(v, b, w, static_cast<double>(std::numeric_limits<X>::max())));
  }
};

template <>
struct Codec<std::string> {
  static std::string type_name() { return "string"; }
  static Value write(const std::string& x) { return Value::string(x); }
  static std::string read(const Value& v, const Bounds& b, const Where& w) {
    return detail::read_string(v, b, w);
  }
};

template <NamedEnum E>
struct Codec<E> {
  static std::vector<std::string_view> names() {
    std::vector<std::string_view> out;
    for (const auto& [value, name] : enum_names(E{})) out.push_back(name);
    return out;
  }
  static std::string type_name() { return "name"; }
  static Value write(E x) {
    for (const auto& [value, name] : enum_names(E{})) {
      if (value == x) return Value::string(std::string(name));
    }
    return Value::string("?");
  }
  static E read(const Value& v, const Bounds&, const Where& w) {
    const std::size_t k = detail::read_name(v, names(), w);
    return std::data(enum_names(E{}))[k].first;
  }
};

template <class X>
struct Codec<std::optional<X>> {
  static std::string type_name() { return Codec<X>::type_name() + " (optional)"; }
  static Value write(const std::optional<X>& x) { return x ? Codec<X>::write(*x) : Value{}; }
  static std::optional<X> read(const Value& v, const Bounds& b, const Where& w) {
    if (v.type == Value::Type::null) return std::nullopt;
    return Codec<X>::read(v, b, w);
  }
};

template <class X>
struct Codec<std::vector<X>> {
  static std::string type_name() { return "list of " + Codec<X>::type_name() + "s"; }
  static Value write(const std::vector<X>& x) {
    Value v = Value::list();
    for (const auto& e : x) v.items.push_back(Codec<X>::write(e));
    return v;
  }
  static std::vector<X> read(const Value& v, const Bounds& b, const Where& w) {
    detail::require_list(v, b, w);
    std::vector<X> out;
    out.reserve(v.items.size());
    for (std::size_t i = 0; i < v.items.size(); ++i)
      out.push_back(Codec<X>::read(v.items[i], b, w.index(i)));
    return out;
  }
};

template <class X, std::size_t N>
struct Codec<std::array<X, N>> {
  static std::string type_name() {
    return "list of " + std::to_string(N) + " " + Codec<X>::type_name() + "s";
  }
  static Value write(const std::array<X, N>& x) {
    Value v = Value::list();
    for (const auto& e : x) v.items.push_back(Codec<X>::write(e));
    return v;
  }
  static std::array<X, N> read(const Value& v, const Bounds& b, const Where& w) {
    detail::require_list(v, b, w, N);
    std::array<X, N> out{};
    for (std::size_t i = 0; i < N; ++i) out[i] = Codec<X>::read(v.items[i], b, w.index(i));
    return out;
  }
};

template <Described S>
struct Codec<S> {
  static std::string type_name() { return schema_of<S>().as_list ? "list" : "map"; }
  static Value write(const S& x) { return write_object(schema_of<S>(), &x); }
  static S read(const Value& v, const Bounds&, const Where& w) {
    S out{};
    read_object(schema_of<S>(), &out, v, w);
    return out;
  }
};

// ---- declaring fields ------------------------------------------------------------------------

/// The handle `Fields<T>::operator()` returns: bounds, chained.
class FieldRef {
 public:
  FieldRef(Schema& s, std::size_t i) : s_(&s), i_(i) {}
  FieldRef& ge(double lo) { return lower(lo, false); }  // >= lo
  FieldRef& gt(double lo) { return lower(lo, true); }   // > lo
  FieldRef& le(double hi) { return upper(hi, false); }  // <= hi
  FieldRef& lt(double hi) { return upper(hi, true); }   // < hi
  /// +inf (and -inf where the lower bound allows) is a value: `T = inf` is "no budget".
  FieldRef& allow_inf() {
    b().allow_inf = true;
    return *this;
  }
  /// A string must be one of these names.
  FieldRef& one_of(std::vector<std::string> names) {
    b().names = std::move(names);
    return *this;
  }
  FieldRef& min_size(std::size_t n) {
    b().min_size = n;
    return *this;
  }
  FieldRef& max_size(std::size_t n) {
    b().max_size = n;
    return *this;
  }

 private:
  Bounds& b() { return s_->fields[i_].bounds; }
  FieldRef& lower(double v, bool open) {
    b().lo = v;
    b().lo_open = open;
    return *this;
  }
  FieldRef& upper(double v, bool open) {
    b().hi = v;
    b().hi_open = open;
    return *this;
  }
  Schema* s_;
  std::size_t i_;
};

/// What describe() fills in for struct T.
template <class T>
class Fields {
 public:
  explicit Fields(Schema& s) : s_(s) {}

  /// Adds the field `key` (snake_case; also the YAML/JSON key and, dashed, the flag) for
  /// `member`. `help` says what it is, with unit and source ("latency budget T in ms, paper
  /// §V-A"); the default is shown from T{}.
  template <class M>
  FieldRef operator()(std::string_view key, M T::*member, std::string_view help) {
    Field f;
    f.key = std::string(key);
    f.help = std::string(help);
    f.type_name = Codec<M>::type_name();
    f.is_bool = std::is_same_v<M, bool> || std::is_same_v<M, std::optional<bool>>;
    f.is_list = detail::is_list<M>::value;
    if constexpr (NamedEnum<M>) {
      for (const auto& [value, name] : enum_names(M{})) f.bounds.names.emplace_back(name);
    }
    f.get = [member](const void* o) { return Codec<M>::write(static_cast<const T*>(o)->*member); };
    f.set = [member](void* o, const Value& v, const Bounds& b, const Where& w) {
      static_cast<T*>(o)->*member = Codec<M>::read(v, b, w);
    };
    if constexpr (Described<M>) {
      f.nested = &schema_of<M>();
      f.member = [member](void* o) -> void* { return &(static_cast<T*>(o)->*member); };
    }
    s_.fields.push_back(std::move(f));
    return FieldRef(s_, s_.fields.size() - 1);
  }

  /// A cross-field check: `ok(object)` false blames `key` with `reason`
  /// (`f.check("neg_iou", [](const TargetOptions& t) { return t.neg_iou <= t.pos_iou; },
  /// "must be <= pos_iou")`). Runs after the struct's fields are read.
  template <class Pred>
  void check(std::string key, Pred ok, std::string reason) {
    s_.checks.push_back([key = std::move(key), ok,
                         reason = std::move(reason)](const void* o) -> std::optional<Violation> {
      if (ok(*static_cast<const T*>(o))) return std::nullopt;
      return Violation{key, reason};
    });
  }
  /// A check that finds its own key and reason (`std::nullopt`: fine).
  void check(std::function<std::optional<Violation>(const T&)> fn) {
    s_.checks.push_back(
        [fn = std::move(fn)](const void* o) { return fn(*static_cast<const T*>(o)); });
  }
  /// Serialise the struct as a list of its fields in order ([lo, hi]) instead of a map.
  void as_list() { s_.as_list = true; }

  /// The fields (and checks) of a described member struct, at this struct's level.
  template <class M>
  void flatten(M T::*member) {
    flatten_at(schema_of<M>(),
               [member](void* o) -> void* { return &(static_cast<T*>(o)->*member); });
  }
  /// The fields (and checks) of a described base struct: the experiment config's `adapt:` map is
  /// adapt::AdaptOptions' keys and its own `test_limit`.
  template <class B>
  void flatten_base() {
    static_assert(std::is_base_of_v<B, T>);
    flatten_at(schema_of<B>(),
               [](void* o) -> void* { return static_cast<B*>(static_cast<T*>(o)); });
  }

 private:
  void flatten_at(const Schema& inner, std::function<void*(void*)> at) {
    const auto cat = [at](const void* o) -> const void* { return at(const_cast<void*>(o)); };
    for (const Field& f : inner.fields) {
      Field g = f;
      g.get = [cat, get = f.get](const void* o) { return get(cat(o)); };
      g.set = [at, set = f.set](void* o, const Value& v, const Bounds& b, const Where& w) {
        set(at(o), v, b, w);
      };
      if (f.member) g.member = [at, m = f.member](void* o) { return m(at(o)); };
      s_.fields.push_back(std::move(g));
    }
    for (const auto& check : inner.checks)
      s_.checks.push_back([cat, check](const void* o) { return check(cat(o)); });
  }
  Schema& s_;
};

/// The schema of T, built once from describe().
template <class T>
const Schema& schema_of() {
  static_assert(Described<T>, "declare the fields: void describe(lde::opt::Fields<T>&) beside T");
  static const Schema s = [] {
    Schema out;
    Fields<T> f(out);
    describe(f);
    const T defaults{};
    out.defaults = write_object(out, &defaults);
    return out;
  }();
  return s;
}

// ---- typed front ----------------------------------------------------------------------------

/// Reads `v` into `out` (see read_object). `path` prefixes every key in errors ("cpd").
template <Described T>
void read(const Value& v, T& out, const std::string& source, const std::string& path = "",
          ErrorKind kind = ErrorKind::config) {
  read_object(schema_of<T>(), &out, v, Where{source, path, kind});
}

/// The canonical form of `o`: its fields in declaration order.
template <Described T>
[[nodiscard]] Value write(const T& o) {
  return write_object(schema_of<T>(), &o);
}

/// Checks every field's bounds and the cross-field checks of a struct built in code or from
/// flags; throws like the readers (no line).
template <Described T>
void check(const T& o, const std::string& source = "", const std::string& path = "",
           ErrorKind kind = ErrorKind::config) {
  T copy = o;
  read_object(schema_of<T>(), &copy, write_object(schema_of<T>(), &o), Where{source, path, kind});
}

}  // namespace lde::opt
