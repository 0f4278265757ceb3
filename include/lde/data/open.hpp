#pragma once
// Opening the `--data` argument of every command:
//   DIR                 the native format (DIR/dataset.yaml), or a real dataset root, auto-detected
//   sim:PRESET[:SEED]   the built-in simulator on the fly, at the preset's default size
// `format` forces a reader ("native", "opv2v", "v2xsim", "dair"); empty = auto-detect.

#include <memory>
#include <string>

#include "lde/core/dataset.hpp"

namespace lde::data {

struct OpenOptions {
  std::string format;  // empty: auto-detect
};

/// Throws UsageError for a spec that names nothing known, DataError for a malformed dataset.
std::unique_ptr<core::Dataset> open_dataset(const std::string& spec, const OpenOptions& options = {});

}  // namespace lde::data
