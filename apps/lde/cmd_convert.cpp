// lde convert: a real dataset (OPV2V / V2XSet, V2X-Sim 2.0, DAIR-V2X-C) to the native format
// (docs/datasets.md, docs/formats.md). Every command's --data also reads these roots directly;
// converting once makes later runs faster (no PCD/JSON parsing, points per object precomputed).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <memory>

#include "command.hpp"
#include "lde/core/error.hpp"
#include "lde/io/dair.hpp"
#include "lde/io/native.hpp"
#include "lde/io/opv2v.hpp"
#include "lde/io/v2xsim.hpp"

namespace {

struct ConvertArgs {
  std::string from;
  std::string src;
  std::string out;
  bool overwrite = false;
  std::string dair_labels = "cooperative";
  std::string dair_split;
  std::string v2xsim_version;
  double intensity_scale = 1.0;
};

lde::cli::Register reg{
    "convert", "Convert an OPV2V, V2X-Sim 2.0 or DAIR-V2X-C dataset to the native format",
    [](CLI::App& app) {
      auto a = std::make_shared<ConvertArgs>();
      app.add_option("--from", a->from, "Source format: opv2v (also V2XSet), v2xsim, dair")
          ->required()
          ->check(CLI::IsMember({"opv2v", "v2xsim", "dair"}));
      app.add_option("src", a->src, "Dataset root (see docs/datasets.md)")->required();
      app.add_option("--out", a->out, "Output directory (written as OUT.partial, renamed when complete)")
          ->required();
      app.add_flag("--overwrite", a->overwrite, "Replace an existing output directory");
      app.add_option("--dair-labels", a->dair_labels,
                     "DAIR-V2X-C ground truth: cooperative (world labels), vehicle or infrastructure (single side)")
          ->capture_default_str()
          ->check(CLI::IsMember({"cooperative", "vehicle", "infrastructure"}));
      app.add_option("--dair-split", a->dair_split,
                     "DAIR-V2X-C devkit split file (cooperative-split-data.json); default: ROOT/cooperative-split-data.json "
                     "if present, else 8:1:1 by batch");
      app.add_option("--v2xsim-version", a->v2xsim_version,
                     "V2X-Sim table folder (v2.0, v2.0-mini, ...); default: the first one found");
      app.add_option("--intensity-scale", a->intensity_scale,
                     "Multiply PCD intensities (DAIR-V2X-C, e.g. 0.00392157 for 0-255 data; OPV2V's come from the rgb red byte)")
          ->capture_default_str();
      return [a] {
        if (!(a->intensity_scale > 0)) throw lde::UsageError("--intensity-scale must be > 0");
        std::unique_ptr<lde::core::Dataset> ds;
        if (a->from == "opv2v") {
          ds = std::make_unique<lde::io::Opv2vDataset>(a->src);
        } else if (a->from == "v2xsim") {
          lde::io::V2xSimOptions o;
          o.version = a->v2xsim_version;
          ds = std::make_unique<lde::io::V2xSimDataset>(a->src, o);
        } else {
          lde::io::DairOptions o;
          o.labels = a->dair_labels == "vehicle"          ? lde::io::DairLabelSource::vehicle
                     : a->dair_labels == "infrastructure" ? lde::io::DairLabelSource::infrastructure
                                                          : lde::io::DairLabelSource::cooperative;
          o.split_file = a->dair_split;
          o.intensity_scale = a->intensity_scale;
          ds = std::make_unique<lde::io::DairDataset>(a->src, o);
        }
        lde::io::NativeWriteOptions w;
        w.overwrite = a->overwrite;
        w.attributes["converted_from"] = a->from;
        w.attributes["source_root"] = a->src;
        if (a->from == "dair") w.attributes["dair_labels"] = a->dair_labels;
        lde::io::write_native_dataset(*ds, a->out, w);
        std::printf("converted %zu frames (%s) from %s to %s\n", ds->size(), a->from.c_str(), a->src.c_str(),
                    a->out.c_str());
        return 0;
      };
    }};

}  // namespace
