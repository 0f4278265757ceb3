#pragma once
// --data, --format, --split and --limit: the options of every command that reads frames of a
// dataset split, declared in one place. A command's argument struct derives from DataArgs (its
// fields keep their names) and calls add_data_options with its own help where it differs.

#include <CLI/CLI.hpp>
#include <cstddef>
#include <string>

namespace lde::cli {

struct DataArgs {
  std::string data;        // a directory or sim:PRESET[:SEED]
  std::string format;      // force a reader; empty: auto-detect
  std::string split;       // the command's default split
  std::size_t limit = 0;   // only the first N frames of the split (0: all)
};

struct DataHelp {
  std::string data = "Dataset: a directory or sim:PRESET[:SEED]";
  std::string split = "Split: train (= adaptation), val, test, all";  // empty: the command has no --split
  std::string limit = "Only the first N frames of the split (0: all)";
  bool required = true;  // --data must be given
};

struct DataOptions {
  CLI::Option* data = nullptr;
  CLI::Option* format = nullptr;
  CLI::Option* split = nullptr;  // null without --split
  CLI::Option* limit = nullptr;
};

inline DataOptions add_data_options(CLI::App& app, DataArgs& a, const DataHelp& help = {}) {
  DataOptions o;
  o.data = app.add_option("--data", a.data, help.data);
  if (help.required) o.data->required();
  o.format = app.add_option("--format", a.format, "Force a dataset reader (native, opv2v, v2xsim, dair); default: auto-detect");
  if (!help.split.empty()) o.split = app.add_option("--split", a.split, help.split)->capture_default_str();
  o.limit = app.add_option("--limit", a.limit, help.limit)->capture_default_str();
  return o;
}

}  // namespace lde::cli
