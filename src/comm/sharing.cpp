#include "lde/comm/sharing.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <set>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"

namespace lde::comm {

namespace {

std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

double budget_seconds(const SharingOptions& o) { return o.budget_ms / 1000.0; }

void check_inputs(const SharingInputs& in) {
  if (in.channels < 1 || in.channels > 65535)
    throw DataError("sharing inputs", "channels",
                    fmt::format("{} is not within 1..65535", in.channels));
  if (in.grid_h < 1 || in.grid_w < 1)
    throw DataError("sharing inputs", "grid",
                    fmt::format("grid {}x{} is empty", in.grid_h, in.grid_w));
  check_unit_map(in.ego_utility, in.grid_h, in.grid_w, "sharing inputs: ego utility D_ego");
  std::set<int> ids;
  const std::size_t chw = static_cast<std::size_t>(in.channels) * in.grid_h * in.grid_w;
  for (std::size_t k = 0; k < in.cavs.size(); ++k) {
    const auto& c = in.cavs[k];
    const std::string what = fmt::format("sharing inputs: cavs[{}] (agent {})", k, c.agent_id);
    if (!ids.insert(c.agent_id).second) throw DataError(what, "agent_id", "duplicate agent id");
    if (!(std::isfinite(c.rate_bps) && c.rate_bps > 0))
      throw DataError(what, "rate_bps", fmt::format("rate {} must be finite and > 0", c.rate_bps));
    check_unit_map(c.utility, in.grid_h, in.grid_w, what + " utility D_i");
    if (!c.features.empty() && c.features.size() != chw)
      throw DataError(what, "features",
                      fmt::format("{} values, expected C×H×W = {}×{}×{}", c.features.size(),
                                  in.channels, in.grid_h, in.grid_w));
  }
}

// The MCKP skeleton: owners, rates, fixed charges; items added by the policies.
struct Planner {
  const SharingInputs& in;
  const SharingOptions& opt;
  CellPartition part;
  PacketCost cost;
  std::vector<std::vector<double>> util;  // [cav][cell]
  MckpInstance inst;

  Planner(const SharingInputs& inputs, const SharingOptions& options)
      : in(inputs),
        opt(options),
        part(inputs.grid_h, inputs.grid_w, options.cell_h, options.cell_w),
        cost{inputs.channels, options.dtype},
        util(cav_cell_utilities(inputs, part)) {
    inst.groups = part.cells();
    inst.budget_s = budget_seconds(options);
    for (const auto& c : in.cavs) {
      inst.owner_rate_bps.push_back(c.rate_bps);
      inst.owner_fixed_bytes.push_back(kFeatureHeaderBytes +
                                       (opt.count_requests_in_budget ? kRequestHeaderBytes : 0));
    }
  }

  std::uint64_t item_bytes(std::uint32_t cell) const {
    return cost.feature_cell_bytes(part.grids(cell)) +
           (opt.count_requests_in_budget ? kCellIndexBytes : 0);
  }
  /// Every (CAV, cell) with a positive gap, in (cell, CAV) order (greedy's tie order).
  void add_positive() {
    std::size_t n = 0;
    for (const auto& u : util)
      n += static_cast<std::size_t>(
          std::count_if(u.begin(), u.end(), [](double v) { return v > 0; }));
    inst.items.reserve(n);
    for (std::uint32_t c = 0; c < part.cells(); ++c)
      for (std::uint32_t k = 0; k < in.cavs.size(); ++k)
        if (util[k][c] > 0) add(k, c);
  }
  void add(std::uint32_t owner, std::uint32_t cell) {
    inst.items.push_back({cell, owner, util[owner][cell], item_bytes(cell)});
  }
  std::vector<std::size_t> identity_order() const {
    std::vector<std::size_t> order(inst.items.size());
    for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
    return order;
  }

  SelectionResult finish(std::string_view policy, const MckpSolution& sol) const {
    SelectionResult r;
    r.policy = std::string(policy);
    r.partition = part;
    r.budget_s = inst.budget_s;
    const std::size_t K = in.cavs.size();
    r.cavs.resize(K);
    for (std::size_t k = 0; k < K; ++k) {
      r.cavs[k].agent_id = in.cavs[k].agent_id;
      r.cavs[k].rate_bps = in.cavs[k].rate_bps;
    }
    for (std::size_t idx : sol.chosen)
      r.cavs[inst.items[idx].owner].cells.push_back(inst.items[idx].group);
    std::vector<double> best_sent(part.cells(), -1.0);
    std::vector<std::uint64_t> charged(K, 0);
    for (std::size_t k = 0; k < K; ++k) {
      auto& s = r.cavs[k];
      std::sort(s.cells.begin(), s.cells.end());
      if (!s.cells.empty()) {
        s.packet_bytes = cost.feature_packet_bytes(s.cells, part);
        s.request_bytes = PacketCost::request_packet_bytes(s.cells.size());
      }
      charged[k] = s.packet_bytes + (opt.count_requests_in_budget ? s.request_bytes : 0);
      if (charged[k] != sol.owner_bytes[k])
        throw Error(
            fmt::format("internal: planner charged {} bytes to agent {} but its packets "
                        "have {}",
                        sol.owner_bytes[k], s.agent_id, charged[k]));
      s.latency_s = charged[k] > 0 ? inst.seconds(static_cast<std::uint32_t>(k), charged[k]) : 0.0;
      for (std::uint32_t c : s.cells) {
        s.utility += util[k][c];
        best_sent[c] = std::max(best_sent[c], util[k][c]);
      }
      r.packet_bytes += s.packet_bytes;
      r.request_bytes += s.request_bytes;
      r.cells_sent += s.cells.size();
    }
    r.latency_used_s = total_seconds(inst, charged);
    for (std::uint32_t c = 0; c < part.cells(); ++c) {
      if (best_sent[c] > 0) r.utility_captured += best_sent[c];
      double m = 0.0;
      for (std::size_t k = 0; k < K; ++k) m = std::max(m, util[k][c]);
      r.utility_available += m;
    }
    return r;
  }
};

class GreedyPolicy final : public SelectionPolicy {
 public:
  std::string_view name() const override { return "greedy"; }
  SelectionResult select(const SharingInputs& in, const SharingOptions& opt) const override {
    Planner p(in, opt);
    p.add_positive();
    return p.finish(name(), greedy_mckp(p.inst));
  }
};

class RandomPolicy final : public SelectionPolicy {
 public:
  std::string_view name() const override { return "random"; }
  SelectionResult select(const SharingInputs& in, const SharingOptions& opt) const override {
    Planner p(in, opt);
    for (std::uint32_t k = 0; k < in.cavs.size(); ++k)
      for (std::uint32_t c = 0; c < p.part.cells(); ++c)
        if (!opt.random_positive_only || p.util[k][c] > 0) p.add(k, c);
    // Fisher–Yates with SplitMix64 (portable: no std:: distribution), keyed by seed and frame.
    std::uint64_t state = opt.seed ^ (in.frame_key * 0x9e3779b97f4a7c15ULL + 0x632be59bd9b4e019ULL);
    auto order = p.identity_order();
    for (std::size_t k = order.size(); k > 1; --k) {
      // Modulo bias ≤ k / 2^64: negligible for any grid.
      const auto j = static_cast<std::size_t>(splitmix64(state) % k);
      std::swap(order[k - 1], order[j]);
    }
    return p.finish(name(), take_in_order(p.inst, order, /*exclusive_groups=*/true));
  }
};

class Where2commPolicy final : public SelectionPolicy {
 public:
  std::string_view name() const override { return "where2comm"; }
  SelectionResult select(const SharingInputs& in, const SharingOptions& opt) const override {
    Planner p(in, opt);
    std::vector<float> score;  // per item: the cell's maximum smoothed confidence
    for (std::uint32_t k = 0; k < in.cavs.size(); ++k) {
      const auto smooth = where2comm_smooth(in.cavs[k].utility, in.grid_h, in.grid_w,
                                            opt.where2comm_kernel, opt.where2comm_sigma);
      for (std::uint32_t c = 0; c < p.part.cells(); ++c) {
        const auto b = p.part.bounds(c);
        float m = 0.0f;
        for (int j = b.row0; j < b.row1; ++j)
          for (int q = b.col0; q < b.col1; ++q)
            m = std::max(m, smooth[static_cast<std::size_t>(j) * in.grid_w + q]);
        if (m > opt.where2comm_threshold) {
          p.add(k, c);
          score.push_back(m);
        }
      }
    }
    // Each CAV decides alone (no constraint 5b); over budget, the most confident cells go first.
    auto order = p.identity_order();
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      if (score[a] != score[b]) return score[a] > score[b];
      if (p.inst.items[a].group != p.inst.items[b].group)
        return p.inst.items[a].group < p.inst.items[b].group;
      return p.inst.items[a].owner < p.inst.items[b].owner;
    });
    return p.finish(name(), take_in_order(p.inst, order, /*exclusive_groups=*/false));
  }
};

class FullPolicy final : public SelectionPolicy {
 public:
  std::string_view name() const override { return "full"; }
  SelectionResult select(const SharingInputs& in, const SharingOptions& opt) const override {
    Planner p(in, opt);
    p.inst.budget_s = std::numeric_limits<double>::infinity();  // T = ∞: LDE-Full
    // With no budget, (5) separates per cell: the optimum takes each positive cell from the CAV
    // with the largest gap for it (ties: the first CAV).
    for (std::uint32_t c = 0; c < p.part.cells(); ++c) {
      std::uint32_t best = 0;
      double u = 0.0;
      for (std::uint32_t k = 0; k < in.cavs.size(); ++k)
        if (p.util[k][c] > u) u = p.util[k][c], best = k;
      if (u > 0) p.add(best, c);
    }
    return p.finish(name(), take_in_order(p.inst, p.identity_order(), /*exclusive_groups=*/true));
  }
};

class AllPolicy final : public SelectionPolicy {
 public:
  std::string_view name() const override { return "all"; }
  SelectionResult select(const SharingInputs& in, const SharingOptions& opt) const override {
    Planner p(in, opt);
    p.inst.budget_s = std::numeric_limits<double>::infinity();  // reference: no budget at all
    for (std::uint32_t k = 0; k < in.cavs.size(); ++k)
      for (std::uint32_t c = 0; c < p.part.cells(); ++c) p.add(k, c);
    return p.finish(name(), take_in_order(p.inst, p.identity_order(), /*exclusive_groups=*/false));
  }
};

}  // namespace

void validate(const SharingOptions& o) {
  const auto names = policy_names();
  if (std::find(names.begin(), names.end(), o.policy) == names.end())
    throw ConfigError(
        "", "sharing.policy",
        fmt::format("unknown policy '{}' (greedy, random, where2comm, full, all)", o.policy));
  if (std::isnan(o.budget_ms) || o.budget_ms < 0)
    throw ConfigError("", "sharing.budget_ms",
                      fmt::format("{} must be >= 0 (inf: no budget)", o.budget_ms));
  if (o.cell_h < 1 || o.cell_w < 1 || o.cell_h > 65535 || o.cell_w > 65535)
    throw ConfigError("", "sharing.cell",
                      fmt::format("cell {}x{} must be within 1..65535", o.cell_h, o.cell_w));
  if (o.where2comm_kernel < 1 || o.where2comm_kernel % 2 == 0 || o.where2comm_kernel > 63)
    throw ConfigError("", "sharing.where2comm_kernel",
                      fmt::format("{} must be an odd size in 1..63", o.where2comm_kernel));
  if (!(std::isfinite(o.where2comm_sigma) && o.where2comm_sigma > 0))
    throw ConfigError("", "sharing.where2comm_sigma",
                      fmt::format("{} must be > 0", o.where2comm_sigma));
  if (!(o.where2comm_threshold >= 0 && o.where2comm_threshold < 1))
    throw ConfigError("", "sharing.where2comm_threshold",
                      fmt::format("{} must be in [0, 1)", o.where2comm_threshold));
}

std::unique_ptr<SelectionPolicy> make_policy(std::string_view name) {
  if (name == "greedy") return std::make_unique<GreedyPolicy>();
  if (name == "random") return std::make_unique<RandomPolicy>();
  if (name == "where2comm") return std::make_unique<Where2commPolicy>();
  if (name == "full") return std::make_unique<FullPolicy>();
  if (name == "all") return std::make_unique<AllPolicy>();
  throw UsageError(
      fmt::format("unknown sharing policy '{}' (greedy, random, where2comm, full, all)", name));
}

std::vector<std::string> policy_names() {
  return {"greedy", "random", "where2comm", "full", "all"};
}

SelectionResult select_features(const SharingInputs& inputs, const SharingOptions& options) {
  validate(options);
  check_inputs(inputs);
  return make_policy(options.policy)->select(inputs, options);
}

MckpInstance build_instance(const SharingInputs& inputs, const SharingOptions& options) {
  validate(options);
  check_inputs(inputs);
  Planner p(inputs, options);
  p.add_positive();
  return p.inst;
}

std::vector<std::vector<double>> cav_cell_utilities(const SharingInputs& in,
                                                    const CellPartition& part) {
  std::vector<std::vector<double>> u;
  u.reserve(in.cavs.size());
  for (const auto& c : in.cavs) u.push_back(cell_gap_utilities(c.utility, in.ego_utility, part));
  return u;
}

std::vector<float> where2comm_smooth(std::span<const float> map, int H, int W, int kernel,
                                     double sigma) {
  if (map.size() != static_cast<std::size_t>(H) * W)
    throw DataError("where2comm", "confidence", "map size is not H×W");
  const int r = kernel / 2;
  // The kernel exp(−(x²+y²)/2σ²)/(2πσ) is separable: two 1-D passes, then the constant.
  std::vector<float> g(kernel);
  for (int t = -r; t <= r; ++t)
    g[t + r] = static_cast<float>(std::exp(-(t * t) / (2.0 * sigma * sigma)));
  const float scale = static_cast<float>(1.0 / (2.0 * std::numbers::pi * sigma));
  std::vector<float> tmp(map.size(), 0.0f), out(map.size(), 0.0f);
  for (int j = 0; j < H; ++j) {
    const float* row = map.data() + static_cast<std::size_t>(j) * W;
    float* dst = tmp.data() + static_cast<std::size_t>(j) * W;
    for (int k = 0; k < W; ++k) {
      float s = 0.0f;
      for (int t = std::max(-r, -k); t <= std::min(r, W - 1 - k); ++t) s += g[t + r] * row[k + t];
      dst[k] = s;
    }
  }
  for (int j = 0; j < H; ++j) {
    float* dst = out.data() + static_cast<std::size_t>(j) * W;
    for (int t = std::max(-r, -j); t <= std::min(r, H - 1 - j); ++t) {
      const float* src = tmp.data() + static_cast<std::size_t>(j + t) * W;
      const float w = g[t + r];
      for (int k = 0; k < W; ++k) dst[k] += w * src[k];
    }
    for (int k = 0; k < W; ++k) dst[k] *= scale;
  }
  return out;
}

SharedFrame share_features(const SharingInputs& inputs, const SharingOptions& options) {
  SharedFrame out;
  out.selection = select_features(inputs, options);
  const auto& part = out.selection.partition;
  const std::size_t hw = static_cast<std::size_t>(inputs.grid_h) * inputs.grid_w;
  for (std::size_t k = 0; k < inputs.cavs.size(); ++k) {
    const auto& cav = inputs.cavs[k];
    const auto& plan = out.selection.cavs[k];
    ReceivedCav rc;
    rc.agent_id = cav.agent_id;
    rc.features.assign(hw * inputs.channels, 0.0f);
    rc.mask.assign(hw, 0);
    if (!plan.cells.empty()) {
      if (cav.features.empty())
        throw DataError(fmt::format("sharing inputs: cavs[{}] (agent {})", k, cav.agent_id),
                        "features", "no features given for a CAV that has cells to send");
      // Learner → CAV: the request; the CAV answers exactly the cells it was asked for.
      const auto request_bytes =
          encode_request({cav.agent_id, inputs.frame_key, inputs.grid_h, inputs.grid_w,
                          part.cell_h(), part.cell_w(), plan.cells});
      const RequestPacket request = decode_request(request_bytes);
      const PacketHeader header{cav.agent_id,    inputs.frame_key, inputs.grid_h, inputs.grid_w,
                                inputs.channels, part.cell_h(),    part.cell_w(), options.dtype};
      const auto packet = encode_features(header, cav.features, request.cells);
      if (packet.size() != plan.packet_bytes || request_bytes.size() != plan.request_bytes)
        throw Error(fmt::format("internal: agent {} packets have {} + {} bytes, the plan {} + {}",
                                cav.agent_id, packet.size(), request_bytes.size(),
                                plan.packet_bytes, plan.request_bytes));
      // CAV → learner.
      const FeaturePacket received = decode_features(packet);
      scatter_features(received, rc.features, rc.mask);
    }
    out.received.push_back(std::move(rc));
  }
  log().debug("sharing {}: {} cells, {} bytes, {:.2f} of {:.2f} ms, utility {:.3f} of {:.3f}",
              out.selection.policy, out.selection.cells_sent, out.selection.packet_bytes,
              out.selection.latency_used_s * 1e3, out.selection.budget_s * 1e3,
              out.selection.utility_captured, out.selection.utility_available);
  return out;
}

}  // namespace lde::comm
