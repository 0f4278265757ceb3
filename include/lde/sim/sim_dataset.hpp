#pragma once
// The built-in simulator as a Dataset (docs/simulator.md): frame i of (preset, seed) is made on the
// fly, identically on every run and thread count. Sequence worlds (town, actors, the static Embree
// scene) are cached; each frame builds a small scene of the moving actors on top.

#include <cstdint>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"
#include "lde/sim/presets.hpp"
#include "lde/sim/world.hpp"

namespace lde::sim {

struct SimOptions {
  std::string preset = "source";  // source | v2xsim | dair (docs/simulator.md)
  std::uint64_t seed = 0;         // sequences differ by (preset, seed, sequence index)
  int sequences = 40;             // split 8:1:1 by sequence
  int frames_per_sequence = 25;   // at 10 Hz (2.5 s)
  int threads = 0;                // ray-casting threads per frame; 0 = hardware concurrency
  bool noise = true;              // range noise, dropout, pose noise (off only for tests)
};

/// The preset's default size, used for `--data sim:PRESET[:SEED]`: source 40 × 25 frames
/// (1000 frames: 32 sequences train, 4 val, 4 test), v2xsim and dair 30 × 25 (750 frames).
/// Throws UsageError for an unknown preset.
SimOptions default_options(const std::string& preset, std::uint64_t seed = 0);

/// Parses "sim:PRESET[:SEED]" (throws UsageError for a malformed spec or unknown preset).
SimOptions parse_sim_spec(const std::string& spec);

/// Everything a frame is made of, before it is turned into a core::Frame (for tests, pictures).
struct FrameWorld {
  std::shared_ptr<const SequenceWorld> world;
  double time_s = 0;
  std::vector<int> actors;  // actors in this frame's scene (geometry k = actors[k])
};

class SimDataset final : public core::Dataset {
 public:
  /// Validates the options (UsageError for an unknown preset, sequences ≤ 0, frames ≤ 0,
  /// threads < 0).
  explicit SimDataset(SimOptions options);
  ~SimDataset() override;

  core::DatasetInfo info() const override;
  std::size_t size() const override;
  core::Frame frame(std::size_t i) const override;
  std::vector<std::string> split_names() const override;

  const SimOptions& options() const { return options_; }
  const Preset& preset() const { return *preset_; }
  /// The (cached) world of sequence `s`.
  std::shared_ptr<const SequenceWorld> sequence(int s) const;
  /// The actors that take part in frame i and the time of the frame.
  FrameWorld frame_world(std::size_t i) const;
  /// Metadata for dataset.yaml: generator, preset, seed, sequences, frames.
  std::vector<std::pair<std::string, std::string>> attributes() const;

 protected:
  std::vector<std::size_t> split_indices(const std::string& name) const override;

 private:
  SimOptions options_;
  const Preset* preset_;
  std::vector<std::string> sequence_split_;
  struct StaticScene;
  struct CacheEntry {
    int sequence;
    std::shared_ptr<const SequenceWorld> world;
    std::shared_ptr<const StaticScene> scene;
  };
  CacheEntry cached(int s) const;
  mutable std::mutex mutex_;
  mutable std::list<CacheEntry> cache_;  // most recently used first
};

}  // namespace lde::sim
