#pragma once
// Wireless channel between a CAV and the learner: Shannon rate with path loss and Rayleigh
// fading (paper §IV-B, eq. 3; defaults §V-A).

#include <Eigen/Geometry>
#include <cstdint>
#include <string_view>
#include <vector>

#include "lde/core/frame.hpp"

namespace lde::comm {

/// Parameters of eq. (3). OFDMA: every CAV gets its own band B (no interference between CAVs).
struct ChannelOptions {
  double bandwidth_hz = 20e6;       // B, paper §V-A (20 MHz per CAV)
  double tx_power_w = 5.0;          // p_i, paper §V-A (5 W)
  double path_loss_exponent = 2.3;  // α, paper §V-A
  double noise_power_dbm = -120.0;  // n0, paper §V-A (−120 dBm = 1e-15 W)
  /// Distances below this are raised to it before d^-α: the far-field path-loss law only holds
  /// beyond a reference distance, and coincident poses would otherwise give an infinite rate.
  /// 1 m is below any real gap between two vehicles' roof-mounted LiDARs. Unit: metres (ours).
  double min_distance_m = 1.0;
  /// |h|² ~ Exp(1) (Rayleigh) drawn per frame and agent from `seed`; false: |h|² = 1 (no fading).
  bool rayleigh_fading = true;  // paper §IV-B ("small-scale fading gain")
  std::uint64_t seed = 0;       // fading seed (ours)
};

/// Throws ConfigError naming the field for a non-finite or out-of-range value.
void validate(const ChannelOptions& options);

/// dBm to watts: P_W = 10^((P_dBm − 30) / 10). −120 dBm → 1e-15 W; 30 dBm → 1 W.
[[nodiscard]] double dbm_to_watt(double dbm);

/// Eq. (3): R = B log2(1 + p d^-α |h|² / n0) in bit/s, with d raised to `min_distance_m`.
/// `fading_gain` is |h|² (≥ 0).
[[nodiscard]] double shannon_rate_bps(double distance_m, double fading_gain,
                                      const ChannelOptions& options);

/// A deterministic 64-bit key of a frame: FNV-1a over `sequence` mixed with `index`. Used to draw
/// the same fading for the same frame on every run.
[[nodiscard]] std::uint64_t frame_key(std::string_view sequence, int index);
[[nodiscard]] std::uint64_t frame_key(const core::Frame& frame);

/// |h|² ~ Exp(1) drawn from (seed, frame_key, agent_id) by inversion of a SplitMix64 uniform in
/// (0, 1): the same triple gives the same gain on every platform (no std:: distribution, whose
/// algorithm is implementation-defined). Always > 0.
[[nodiscard]] double rayleigh_fading_gain(std::uint64_t seed, std::uint64_t frame_key,
                                          int agent_id);

/// The state of one CAV → learner link in one frame.
struct LinkState {
  int agent_id = 0;
  double distance_m = 0.0;   // between the two sensor origins (3-D, world frame), before the guard
  double fading_gain = 1.0;  // |h|²
  double rate_bps = 0.0;     // eq. (3)
};

/// Link from the CAV at `T_world_from_cav` to the learner at `T_world_from_learner` (sensor poses).
[[nodiscard]] LinkState link_state(const Eigen::Isometry3d& T_world_from_learner,
                                   const Eigen::Isometry3d& T_world_from_cav, int agent_id,
                                   std::uint64_t frame_key, const ChannelOptions& options);

/// Links of every CAV of `frame` (agents[1..], agents[0] is the learner), in agent order, with the
/// fading keyed by frame_key(frame). Empty when the frame has only the learner.
[[nodiscard]] std::vector<LinkState> frame_links(const core::Frame& frame,
                                                 const ChannelOptions& options);

}  // namespace lde::comm
