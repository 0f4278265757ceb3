#pragma once
// Random sharing instances with the structure of real utility maps, for the optimality-gap
// measurement (`lde share-gap`), the tests and the benchmarks. Not uniform noise: utility maps are
// sparse blobs where objects are, each agent sees an object with a probability that falls with
// distance and random occlusion, and the CAVs are spread around the learner.
//
// Model (all draws from SplitMix64 on `seed`, deterministic on every platform):
// - The learner sits at the grid centre; CAV k at a uniform position in the BEV range with
//   distance to the learner in [min_cav_distance_m, max_cav_distance_m].
// - Objects: Poisson(objects_mean · A / (102.4 m)²) positions uniform in the grid, A = H·W·res²
//   the area the grid covers (densities are per the paper's 256×256 map at 0.4 m).
// - Agent a sees object o with probability exp(−d_ao / visibility_range_m) · (1 − occlusion_prob);
//   seen: peak ~ U(0.6, 0.95), else U(0, 0.25). Agents only have utility within sensor_range_m.
// - Clutter: per agent Poisson(clutter_mean · A / (102.4 m)²) false blobs, peak ~ U(0.05, 0.4).
// - D_a = max over blobs of peak · exp(−r² / 2σ²), σ = max(blob_sigma_m / res_m, 0.6) grids,
//   zero below 0.01; optionally a floor U(0, background) on every grid in range.
// - Rates: eq. (3) with the CAV's distance and Rayleigh fading keyed by (seed, agent).

#include <cstdint>
#include <vector>

#include "lde/comm/channel.hpp"
#include "lde/comm/sharing.hpp"

namespace lde::comm {

struct SyntheticOptions {
  int grid_h = 256, grid_w = 256;  // the paper's 256×256 map
  double res_m = 0.4;              // metres per grid (paper profile)
  int cavs = 5;
  int channels = 64;                 // C of the features on the wire
  bool features = false;             // also draw C×H×W features ~ N(0, 1)
  double objects_mean = 40.0;        // objects per (102.4 m)² (v2xsim: dense urban traffic)
  double clutter_mean = 8.0;         // false blobs per agent per (102.4 m)²
  double blob_sigma_m = 1.0;         // σ of an object's blob, metres (≈ a car's half width)
  double visibility_range_m = 40.0;  // e-folding distance of the detection probability
  double occlusion_prob = 0.3;       // chance an object is hidden from an agent
  double sensor_range_m = 70.0;      // no utility beyond it (v2xsim LiDAR range)
  /// Confidence floor: every grid in an agent's range gets U(0, background) (0: off). Real
  /// sigmoid maps are never exactly 0, so their gaps are positive almost everywhere.
  double background = 0.0;
  double min_cav_distance_m = 5.0;
  double max_cav_distance_m = 70.0;  // CAVs within 70 m of the learner (docs/simulator.md)
  ChannelOptions channel;            // eq. (3); channel.seed is ignored, `seed` is used
};

/// Owns the buffers a SharingInputs points into.
struct SyntheticScene {
  int grid_h = 0, grid_w = 0, channels = 0;
  std::vector<float> ego_utility;                // H×W
  std::vector<std::vector<float>> cav_utility;   // per CAV, H×W
  std::vector<std::vector<float>> cav_features;  // per CAV, C×H×W (empty unless asked for)
  std::vector<LinkState> links;                  // per CAV
  std::uint64_t frame_key = 0;

  /// Spans into this scene (keep the scene alive while the inputs are used).
  SharingInputs inputs() const;
};

[[nodiscard]] SyntheticScene make_synthetic_scene(const SyntheticOptions& options,
                                                  std::uint64_t seed);

}  // namespace lde::comm
