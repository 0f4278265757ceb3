// lde: the command line of LDE. Parsing and I/O only; the work is in the libraries.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <map>

#include "command.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/runtime.hpp"
#ifdef LDE_WITH_TORCH
#include "lde/nn/torch_log.hpp"
#endif

namespace lde::cli {
std::vector<CommandSpec>& registry() {
  static std::vector<CommandSpec> commands;
  return commands;
}
}  // namespace lde::cli

namespace {

// Exit codes (docs/architecture.md#errors-and-exit-codes): 0 ok, 1 internal error, 2 usage /
// configuration, 3 bad data.
constexpr int kExitInternal = 1;
constexpr int kExitUsage = 2;
constexpr int kExitData = 3;

int report(const char* kind, const std::string& what, int code) {
  std::fprintf(stderr, "lde: %s%s\n", kind, what.c_str());
  return code;
}

}  // namespace

int main(int argc, char** argv) {
  // Before any large allocation: keep freed memory for reuse (core/runtime.hpp says why).
  lde::core::keep_freed_memory();
#ifdef LDE_WITH_TORCH
  // Before any torch work: LibTorch's glog lines and c10 warnings go to lde::log() at debug.
  lde::nn::init_torch_logging();
#endif
  CLI::App app{
      "LDE - Learning from Distributed Eyes: collaborative-perception-driven adaptation of a "
      "LiDAR 3-D detector"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "lde 0.1.0");
  std::string log_level = "info";
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error, off")
      ->capture_default_str();

  auto& commands = lde::cli::registry();
  std::sort(commands.begin(), commands.end(),
            [](const auto& a, const auto& b) { return a.name < b.name; });
  std::map<CLI::App*, lde::cli::Action> actions;
  for (const auto& spec : commands) {
    CLI::App* sub = app.add_subcommand(spec.name, spec.description);
    actions[sub] = spec.setup(*sub);
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : kExitUsage;
  }

  try {
    lde::set_log_level(log_level);
    for (const auto& [sub, action] : actions) {
      if (sub->parsed()) return action();
    }
    return kExitUsage;
  } catch (const lde::UsageError& e) {
    return report("usage error: ", e.what(), kExitUsage);
  } catch (const lde::ConfigError& e) {
    return report("config error: ", e.what(), kExitUsage);
  } catch (const lde::DataError& e) {
    return report("bad data: ", e.what(), kExitData);
  } catch (const lde::IoError& e) {
    return report("i/o error: ", e.what(), kExitData);
  } catch (const lde::Error& e) {
    return report("error: ", e.what(), kExitInternal);
  } catch (const std::exception& e) {
    return report("internal error: ", e.what(), kExitInternal);
  }
}
