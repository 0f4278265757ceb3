// Opening the `--data` argument of every command (include/lde/data/open.hpp).
//
// The dispatch is one explicit table, so each reader is one entry:
//   1. `sim:PRESET[:SEED]` specs are handled first (simulator; see the marked place below).
//   2. Directory formats: `kFormats`, tried in order for auto-detection; `--format NAME` picks one
//      by name. Each entry says how to recognise a root and how to open it. The dataset readers
//      add OPV2V / V2X-Sim 2.0 / DAIR-V2X-C entries to the table (marked place below).
#include "lde/data/open.hpp"

#include <filesystem>
#include <functional>
#include <string_view>
#include <vector>

#include "lde/core/error.hpp"
#include "lde/io/dair.hpp"
#include "lde/io/native.hpp"
#include "lde/io/opv2v.hpp"
#include "lde/io/v2xsim.hpp"
#include "lde/sim/sim_dataset.hpp"

namespace lde::data {

namespace {

namespace fs = std::filesystem;

struct DirectoryFormat {
  std::string name;         // the value of OpenOptions::format
  std::string description;  // shown in the error listing what is accepted
  std::function<bool(const fs::path&)> detect;
  std::function<std::unique_ptr<core::Dataset>(const fs::path&)> open;
};

const std::vector<DirectoryFormat>& directory_formats() {
  static const std::vector<DirectoryFormat> kFormats{
      {"native", "LDE native dataset (DIR/dataset.yaml, docs/formats.md)",
       [](const fs::path& dir) { return fs::is_regular_file(dir / "dataset.yaml"); },
       [](const fs::path& dir) { return std::make_unique<io::NativeDataset>(dir); }},
      // Dataset readers (docs/datasets.md). Each `detect` looks for its format's own markers;
      // the marker-file checks come before OPV2V's folder walk.
      {"dair", "DAIR-V2X-C root (cooperative/, vehicle-side/, infrastructure-side/ data_info.json)",
       [](const fs::path& dir) { return io::is_dair_root(dir); },
       [](const fs::path& dir) { return std::make_unique<io::DairDataset>(dir); }},
      {"v2xsim", "V2X-Sim 2.0 root (v2.0*/scene.json, sample.json, ...; sweeps/LIDAR_TOP_id_k)",
       [](const fs::path& dir) { return io::is_v2xsim_root(dir); },
       [](const fs::path& dir) { return std::make_unique<io::V2xSimDataset>(dir); }},
      {"opv2v", "OPV2V / V2XSet tree (split/scenario/agent/timestamp.pcd + .yaml)",
       [](const fs::path& dir) { return io::is_opv2v_root(dir); },
       [](const fs::path& dir) { return std::make_unique<io::Opv2vDataset>(dir); }},
  };
  return kFormats;
}

constexpr std::string_view kSimPrefix = "sim:";

std::string accepted_list() {
  std::string s = "accepted: sim:PRESET[:SEED] (the built-in simulator)";
  for (const auto& f : directory_formats())
    s += "; a directory in format '" + f.name + "' — " + f.description;
  return s;
}

std::string format_names() {
  std::string s;
  for (const auto& f : directory_formats()) s += (s.empty() ? "" : ", ") + f.name;
  return s;
}

}  // namespace

std::unique_ptr<core::Dataset> open_dataset(const std::string& spec, const OpenOptions& options) {
  if (spec.empty()) throw UsageError("--data is empty; " + accepted_list());

  if (spec.starts_with(kSimPrefix)) {
    // Simulator at the preset's default size (sim::default_options); parse_sim_spec throws
    // UsageError for an unknown preset or a malformed seed.
    return std::make_unique<sim::SimDataset>(sim::parse_sim_spec(spec));
  }

  const fs::path dir(spec);
  std::error_code ec;
  if (!fs::exists(dir, ec))
    throw UsageError("--data '" + spec + "': no such file or directory; " + accepted_list());
  if (!fs::is_directory(dir, ec))
    throw UsageError("--data '" + spec + "': not a directory; " + accepted_list());

  const auto& formats = directory_formats();
  if (!options.format.empty()) {
    for (const auto& f : formats) {
      if (f.name == options.format) return f.open(dir);
    }
    throw UsageError("unknown dataset format '" + options.format + "' (known: " + format_names() +
                     ")");
  }
  for (const auto& f : formats) {
    if (f.detect(dir)) return f.open(dir);
  }
  throw UsageError("--data '" + spec + "': not a dataset directory this build recognises; " +
                   accepted_list());
}

}  // namespace lde::data
