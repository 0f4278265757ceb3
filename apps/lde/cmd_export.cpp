// lde export: write a dataset (native directory, sim:PRESET[:SEED], or any reader's root) in a
// format other tools read. v1: --to opv2v, an OPV2V tree that OpenCOOD-style loaders read
// (docs/datasets.md).
#include <CLI/CLI.hpp>
#include <cstdio>

#include "command.hpp"
#include "lde/data/open.hpp"
#include "lde/io/opv2v.hpp"

namespace {

struct ExportArgs {
  std::string to;
  std::string data;
  std::string format;
  std::string out;
  bool overwrite = false;
};

lde::cli::Register reg{
    "export", "Write a dataset as an OPV2V tree (for OpenCOOD-style tools)",
    [](CLI::App& app) {
      auto a = std::make_shared<ExportArgs>();
      app.add_option("--to", a->to, "Target format: opv2v")->required()->check(CLI::IsMember({"opv2v"}));
      app.add_option("data", a->data, "Dataset: a directory or sim:PRESET[:SEED]")->required();
      app.add_option("--format", a->format, "Force the input reader (native, opv2v, v2xsim, dair); default: auto-detect");
      app.add_option("--out", a->out, "Output directory (written as OUT.partial, renamed when complete)")->required();
      app.add_flag("--overwrite", a->overwrite, "Replace an existing output directory");
      return [a] {
        const auto ds = lde::data::open_dataset(a->data, {.format = a->format});
        lde::io::Opv2vExportOptions o;
        o.overwrite = a->overwrite;
        lde::io::export_opv2v(*ds, a->out, o);
        std::printf("exported %zu frames from %s to %s (OPV2V layout)\n", ds->size(), a->data.c_str(), a->out.c_str());
        return 0;
      };
    }};

}  // namespace
