#pragma once
// The lde command line is a set of subcommands, one per file in apps/lde/ (torch ones in
// apps/lde/nn/). Each file registers itself with a static `Register`, so adding a command
// touches no other file:
//
//   namespace { lde::cli::Register reg{"gt", "Write the learner's ground truth as JSON",
//       [](CLI::App& app) { auto opts = ...; app.add_option(...);
//                           return [opts] { ...; return 0; }; }}; }
//
// The setup function declares the options and returns the action to run when the subcommand is
// chosen. Actions throw lde::Error subclasses for bad input; main maps them to exit codes.

#include <CLI/CLI.hpp>
#include <functional>
#include <string>
#include <vector>

namespace lde::cli {

using Action = std::function<int()>;
using Setup = std::function<Action(CLI::App&)>;

struct CommandSpec {
  std::string name;
  std::string description;
  Setup setup;
};

std::vector<CommandSpec>& registry();

struct Register {
  Register(std::string name, std::string description, Setup setup) {
    registry().push_back({std::move(name), std::move(description), std::move(setup)});
  }
};

}  // namespace lde::cli
