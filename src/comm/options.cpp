#include "lde/comm/options.hpp"

namespace lde::comm {

void describe(opt::Fields<SharingOptions>& f) {
  using O = SharingOptions;
  f("policy", &O::policy, "selection policy (docs/sharing.md)")
      .one_of({"greedy", "random", "where2comm", "full", "all"});
  f("budget_ms", &O::budget_ms, "latency budget T in ms, paper §V-A; inf: no budget")
      .ge(0)
      .allow_inf();
  f("cell_h", &O::cell_h, "cell height a_h in grids").ge(1).le(65535);
  f("cell_w", &O::cell_w, "cell width a_w in grids").ge(1).le(65535);
  f("dtype", &O::dtype, "feature dtype on the wire");
  f("count_requests_in_budget", &O::count_requests_in_budget,
    "charge the learner -> CAV requests against T too (ours; paper (5c): off)");
  f("seed", &O::seed, "random policy seed (ours)");
  f("random_positive_only", &O::random_positive_only,
    "random: draw only cells with a positive gap (paper §V-C: off)");
  f("where2comm_kernel", &O::where2comm_kernel, "where2comm Gaussian kernel size k, odd")
      .ge(1)
      .le(63);
  f("where2comm_sigma", &O::where2comm_sigma, "where2comm Gaussian sigma in grids").gt(0);
  f("where2comm_threshold", &O::where2comm_threshold, "where2comm confidence threshold")
      .ge(0)
      .lt(1);
  f.check(
      "where2comm_kernel", [](const O& o) { return o.where2comm_kernel % 2 == 1; }, "must be odd");
}

void describe(opt::Fields<ChannelOptions>& f) {
  using O = ChannelOptions;
  f("bandwidth_hz", &O::bandwidth_hz, "B per CAV in Hz, paper §V-A").gt(0);
  f("tx_power_w", &O::tx_power_w, "transmit power p_i in W, paper §V-A").gt(0);
  f("path_loss_exponent", &O::path_loss_exponent, "path-loss exponent alpha, paper §V-A").gt(0);
  f("noise_power_dbm", &O::noise_power_dbm, "noise power n0 in dBm, paper §V-A");
  f("min_distance_m", &O::min_distance_m, "distances below this are raised to it, m (ours)").gt(0);
  f("rayleigh_fading", &O::rayleigh_fading, "Rayleigh fading |h|^2 ~ Exp(1), paper §IV-B");
  f("seed", &O::seed, "fading seed (ours)");
}

}  // namespace lde::comm
