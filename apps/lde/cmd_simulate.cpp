// lde simulate: make a dataset with the built-in simulator (docs/simulator.md) and write it in the
// native format. The files equal the frames `--data sim:PRESET:SEED` makes on the fly (same preset,
// seed and size), on any thread count.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <optional>

#include "command.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/native.hpp"
#include "lde/sim/sim_dataset.hpp"

namespace {

struct SimulateArgs {
  std::string preset = "source";
  std::optional<int> sequences;  // default: the preset's default size
  std::optional<int> frames;
  std::uint64_t seed = 0;
  int threads = 0;
  std::string out;
  bool overwrite = false;
  bool exact = false;
};

lde::cli::Register reg{
    "simulate",
    "Simulate a multi-agent LiDAR dataset (presets source, v2xsim, dair) in the native format",
    [](CLI::App& app) {
      auto a = std::make_shared<SimulateArgs>();
      app.add_option("--preset", a->preset,
                     "Domain preset: source, v2xsim, dair (docs/simulator.md)")
          ->capture_default_str();
      app.add_option(
          "--sequences", a->sequences,
          "Number of sequences, split 8:1:1 train/val/test (default: source 40, v2xsim/dair 30)");
      app.add_option("--frames", a->frames, "Frames per sequence at 10 Hz (default 25, at most 50)");
      app.add_option("--seed", a->seed, "Seed; sequences differ by (preset, seed, index)")
          ->capture_default_str();
      app.add_option("--threads", a->threads,
                     "Ray-casting threads (0: all cores); the output does not depend on it")
          ->capture_default_str();
      app.add_option("--out", a->out,
                     "Output directory (written as OUT.partial, renamed when complete)")
          ->required();
      app.add_flag("--overwrite", a->overwrite, "Replace an existing output directory");
      app.add_flag("--exact", a->exact,
                   "No range noise, dropout or pose noise (for tests and figures)");
      return [a] {
        lde::sim::SimOptions o = lde::sim::default_options(a->preset, a->seed);
        if (a->sequences) o.sequences = *a->sequences;
        if (a->frames) o.frames_per_sequence = *a->frames;
        o.threads = a->threads;
        o.noise = !a->exact;
        const lde::sim::SimDataset dataset(o);  // validates: UsageError for F <= 0 etc.
        lde::log().info("lde simulate: preset {}, seed {}: {} sequences × {} frames ({} frames), to {}",
                        o.preset, o.seed, o.sequences, o.frames_per_sequence, dataset.size(), a->out);
        lde::io::NativeWriteOptions w;
        w.overwrite = a->overwrite;
        for (const auto& [k, v] : dataset.attributes()) w.attributes[k] = v;
        lde::io::write_native_dataset(dataset, a->out, w);
        std::printf("wrote %zu frames (%d sequences × %d, preset %s, seed %llu) to %s\n",
                    dataset.size(), o.sequences, o.frames_per_sequence, o.preset.c_str(),
                    static_cast<unsigned long long>(o.seed), a->out.c_str());
        return 0;
      };
    }};

}  // namespace
