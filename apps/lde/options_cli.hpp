#pragma once
// The options schema (lde/core/options.hpp) as command-line flags: every field of a struct
// becomes `--<prefix>-<key>` (underscores as dashes; nested structs add their key), its help
// shows the default and the bounds, and a value is checked by the field's bounds as it is parsed
// (a ConfigError naming the flag). Bools are `--x` / `--no-x`; lists take comma-separated values
// (`--occupancy-parts 9,7,5`).
//
//   lde::cli::add_fields(app, a->sharing, "share");  // --share-budget-ms, --share-policy, ...
//   ...after parsing:
//   lde::cli::check_fields(a->sharing, "share");     // cross-field checks, named by flag

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "lde/core/error.hpp"
#include "lde/core/options.hpp"

namespace lde::cli {

/// The flag of a key path under a prefix: ("share", "budget_ms") -> "--share-budget-ms";
/// ("", "eps.eps_max") -> "--eps-eps-max".
inline std::string flag_of(const std::string& prefix, const std::string& path) {
  std::string name = prefix.empty() ? path : prefix + "-" + path;
  for (char& c : name) {
    if (c == '_' || c == '.') c = '-';
  }
  return "--" + name;
}

namespace detail {

inline std::string help_of(const opt::Field& f, const opt::Value& current) {
  std::string h = f.help;
  std::string extra = "default: " + opt::to_text(current);
  if (const std::string b = f.bounds.describe(); !b.empty()) extra += "; " + b;
  if (f.bounds.allow_inf) extra += "; inf allowed";
  return h + " (" + extra + ")";
}

// CLI11's placeholder after the flag: NUMBER, INT, NAME, TEXT (a list: CLI11 adds "...").
inline std::string placeholder(const opt::Field& f) {
  const std::string& t = f.type_name;
  const auto has = [&](const char* w) {
    return f.is_list ? t.find(w) != std::string::npos : t.rfind(w, 0) == 0;
  };
  return has("number") ? "NUMBER" : has("integer") ? "INT" : has("name") ? "NAME" : "TEXT";
}

inline void add_schema(CLI::App& app, const opt::Schema& schema, void* object,
                       const std::string& prefix, const std::string& group) {
  for (const opt::Field& f : schema.fields) {
    const std::string flag = flag_of(prefix, f.key);
    if (f.nested) {
      add_schema(app, *f.nested, f.member(object), flag.substr(2), group);
      continue;
    }
    const std::string help = help_of(f, f.get(object));
    const opt::Where where{"", flag, opt::ErrorKind::config};
    CLI::Option* o = nullptr;
    if (f.is_bool) {
      o = app.add_flag_function(
          flag + ",!--no-" + flag.substr(2),
          [&f, object, where](std::int64_t count) {
            f.set(object, opt::Value::boolean(count > 0), f.bounds, where);
          },
          help);
    } else if (f.is_list) {
      o = app.add_option_function<std::vector<std::string>>(
                 flag,
                 [&f, object, where](const std::vector<std::string>& items) {
                   opt::Value v = opt::Value::list();
                   for (const auto& s : items) v.items.push_back(opt::Value::text(s));
                   f.set(object, v, f.bounds, where);
                 },
                 help)
              ->delimiter(',');
    } else {
      o = app.add_option_function<std::string>(
          flag,
          [&f, object, where](const std::string& s) {
            f.set(object, opt::Value::text(s), f.bounds, where);
          },
          help);
    }
    if (!f.is_bool) o->type_name(placeholder(f));
    if (!group.empty()) o->group(group);
  }
}

}  // namespace detail

/// Adds a flag for every field of `options` (which must outlive the parse), named under
/// `prefix` ("" for none), in the help group `group` ("" for the app's default).
template <opt::Described T>
void add_fields(CLI::App& app, T& options, const std::string& prefix = "",
                const std::string& group = "") {
  detail::add_schema(app, opt::schema_of<T>(), &options, prefix, group);
}

/// The struct's cross-field checks (and every bound, again) after parsing; a ConfigError names
/// the flag (`--fov-eps-eps-min: must be <= eps_max`).
template <opt::Described T>
void check_fields(const T& options, const std::string& prefix = "") {
  try {
    opt::check(options);
  } catch (const ConfigError& e) {
    std::string reason = e.what();
    const std::string head = e.key() + ": ";
    if (reason.rfind(head, 0) == 0) reason = reason.substr(head.size());
    const std::size_t bracket = e.key().find('[');
    const std::string key = e.key().substr(0, bracket);
    const std::string index = bracket == std::string::npos ? "" : e.key().substr(bracket);
    throw ConfigError("", flag_of(prefix, key) + index, reason);
  }
}

}  // namespace lde::cli
