#pragma once
// The sharing planner (paper §IV-B, docs/sharing.md): which cells each CAV sends to the learner
// under the latency budget T, and the round trip of those cells through the wire format.
//
// Thin call for the CP model (all buffers contiguous float32, the learner's grid):
//   comm::SharingInputs in{.grid_h = H, .grid_w = W, .channels = C, .ego_utility = D_ego,
//                          .frame_key = comm::frame_key(frame)};
//   auto links = comm::frame_links(frame, channel_options);  // rate per CAV, eq. (3)
//   for each CAV i: in.cavs.push_back({agent_id, links[i].rate_bps, D_i, F_i});
//   auto shared = comm::share_features(in, options);
//   // shared.received[i].features (C×H×W, zeros outside S_i) and .mask (H×W) go into the fusion;
//   // shared.selection has the per-CAV accounting (rate, bytes, cells, latency, utility).

#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "lde/comm/mckp.hpp"
#include "lde/comm/packet.hpp"
#include "lde/comm/partition.hpp"

namespace lde::comm {

/// One CAV as the planner sees it.
struct CavInput {
  int agent_id = 0;
  double rate_bps = 0.0;           // R_i, eq. (3) (channel.hpp); > 0
  std::span<const float> utility;  // D_i: H×W in [0, 1], learner grid (Φ_Util of its features)
  std::span<const float>
      features;  // F_i: C×H×W float32, learner grid; may be empty for planning only
};

struct SharingInputs {
  int grid_h = 0, grid_w = 0;          // H, W of the learner's BEV grid
  int channels = 0;                    // C of the shared features (sets the packet size)
  std::span<const float> ego_utility;  // D_ego: H×W in [0, 1]
  std::vector<CavInput> cavs;
  std::uint64_t frame_key = 0;  // channel.hpp frame_key: packet headers, random policy draw
};

struct SharingOptions {
  std::string policy = "greedy";  // greedy | random | where2comm | full | all (docs/sharing.md)
  double budget_ms = 300.0;       // T, paper §V-A; +inf = no budget
  int cell_h = 4, cell_w = 4;     // a_h × a_w (paper §IV-B; default 4×4)
  FeatureDtype dtype = FeatureDtype::fp32;  // on the wire (ours: the features' own dtype)
  /// Charge the learner → CAV request packets against T too (at the same rate R_i, assuming a
  /// reciprocal channel). The paper's (5c) counts only the feature upload; off by default. Either
  /// way the request bytes are reported.
  bool count_requests_in_budget = false;
  std::uint64_t seed = 0;  // random policy (ours)
  /// random: candidates are only (CAV, cell) pairs with a positive gap. Off by default: the
  /// paper's random ablation "wastes bandwidth on irrelevant data" (§V-C), i.e. draws from every
  /// cell of every CAV.
  bool random_positive_only = false;
  // where2comm (Hu et al. 2022; OpenCOOD's Communication module): smooth the CAV's own
  // confidence map with a k×k Gaussian of weights exp(−r²/2σ²)/(2πσ), zero padding, and send the
  // cells whose smoothed maximum exceeds the threshold.
  int where2comm_kernel = 5;           // k (OpenCOOD Where2comm)
  double where2comm_sigma = 1.0;       // σ in grids (OpenCOOD Where2comm)
  double where2comm_threshold = 0.01;  // OpenCOOD Where2comm
};

/// Throws ConfigError naming the key (sharing.budget_ms, sharing.cell, ...) for a bad value.
void validate(const SharingOptions& options);

/// What one CAV sends in the plan.
struct CavSelection {
  int agent_id = 0;
  double rate_bps = 0.0;
  std::vector<std::uint32_t> cells;  // selected cells, ascending (S_i at cell level)
  std::size_t packet_bytes = 0;      // encoded feature packet (0: nothing is sent)
  std::size_t request_bytes = 0;     // encoded request learner → CAV (0: nothing requested)
  double latency_s = 0.0;            // packet (+ request when counted in the budget) · 8 / R_i
  double utility = 0.0;              // Σ of its cells' utility gap
};

struct SelectionResult {
  std::string policy;
  CellPartition partition;
  std::vector<CavSelection> cavs;  // in input order
  double budget_s = 0.0;
  /// Σ_i latency_s in CAV order: what (5c) bounds. May exceed budget_s only for `full`/`all`,
  /// which have no budget.
  double latency_used_s = 0.0;
  /// Σ over cells of the largest gap utility among the CAVs that send the cell (= the objective
  /// (5a) when each cell comes from one CAV; where2comm and all may send a cell twice).
  double utility_captured = 0.0;
  /// Σ over cells of max_i gap utility: what unlimited, coordinated sharing (`full`) captures.
  double utility_available = 0.0;
  std::size_t packet_bytes = 0, request_bytes = 0, cells_sent = 0;
};

/// A selection policy. Implementations: greedy, random, where2comm, full, all.
class SelectionPolicy {
 public:
  virtual ~SelectionPolicy() = default;
  virtual std::string_view name() const = 0;
  [[nodiscard]] virtual SelectionResult select(const SharingInputs& inputs,
                                               const SharingOptions& options) const = 0;
};

/// Throws UsageError for an unknown name.
[[nodiscard]] std::unique_ptr<SelectionPolicy> make_policy(std::string_view name);
/// The names make_policy accepts.
[[nodiscard]] std::vector<std::string> policy_names();

/// Validates inputs and options, runs options.policy. Throws DataError for bad maps (size, NaN,
/// outside [0, 1]), a non-positive rate, duplicate agent ids; ConfigError for bad options.
[[nodiscard]] SelectionResult select_features(const SharingInputs& inputs,
                                              const SharingOptions& options);

/// The MCKP of problem (5) for these inputs: group = cell, owner = CAV (input order), value =
/// cell gap utility (> 0 only), bytes = the exact packet cost (+ request cost when counted);
/// fixed charge = packet header (+ request header). Exposed for the gap measurements.
[[nodiscard]] MckpInstance build_instance(const SharingInputs& inputs,
                                          const SharingOptions& options);

/// Per CAV (input order) and cell: the gap utility Σ_Ω max(D_i − D_ego, 0).
[[nodiscard]] std::vector<std::vector<double>> cav_cell_utilities(const SharingInputs& inputs,
                                                                  const CellPartition& partition);

/// The smoothed confidence where2comm thresholds (H×W): Gaussian k×k of `map`, zero padding.
[[nodiscard]] std::vector<float> where2comm_smooth(std::span<const float> map, int grid_h,
                                                   int grid_w, int kernel, double sigma);

/// One CAV's reconstructed contribution at the learner.
struct ReceivedCav {
  int agent_id = 0;
  std::vector<float> features;     // C×H×W: decoded blocks, 0 elsewhere (P_i = S_i ⊙ F_i)
  std::vector<std::uint8_t> mask;  // H×W: 1 on received grids (S_i)
};

struct SharedFrame {
  SelectionResult selection;
  std::vector<ReceivedCav> received;  // aligned with selection.cavs
};

/// Plans with options.policy, then for each CAV encodes its request and its feature packet
/// (from CavInput::features, which must be C×H×W), checks the encoded sizes against the plan,
/// decodes them and scatters into dense buffers: the learner's view after the exchange.
[[nodiscard]] SharedFrame share_features(const SharingInputs& inputs,
                                         const SharingOptions& options);

}  // namespace lde::comm
