#include "lde/nn/cp_sharing.hpp"

#include <cmath>
#include <span>
#include <string>

#include "lde/comm/mckp.hpp"
#include "lde/comm/record.hpp"
#include "lde/core/error.hpp"

namespace lde::nn {

FeatureSharing::FeatureSharing(comm::SharingOptions sharing, comm::ChannelOptions channel, bool lp_bound)
    : sharing_(std::move(sharing)), channel_(channel), lp_bound_(lp_bound) {
  comm::validate(sharing_);
  comm::validate(channel_);
}

nlohmann::json FeatureSharing::options_json() const {
  nlohmann::json j = comm::to_json(sharing_);
  j["channel"] = comm::to_json(channel_);
  return j;
}

torch::Tensor FeatureSharing::operator()(const core::Frame& frame, AgentMaps& maps) {
  const std::int64_t N = maps.agents();
  if (!maps.utility.defined()) throw UsageError("FeatureSharing: the maps have no utility (encode with_utility)");
  const std::int64_t C = maps.features.size(1), H = maps.features.size(2), W = maps.features.size(3);
  const torch::Device device = maps.features.device();
  const std::vector<comm::LinkState> links = comm::frame_links(frame, channel_);
  if (static_cast<std::int64_t>(links.size()) != N - 1) {
    throw DataError(frame.sequence + "/" + std::to_string(frame.index), "agents",
                    std::to_string(N - 1) + " CAVs encoded but " + std::to_string(links.size()) + " links");
  }
  const torch::Tensor utility = maps.utility.to(torch::kCPU, torch::kFloat32).contiguous();
  torch::Tensor features = maps.features.to(torch::kCPU, torch::kFloat32).contiguous();
  const auto plane = static_cast<std::size_t>(H * W);
  const auto volume = static_cast<std::size_t>(C) * plane;

  comm::SharingInputs in;
  in.grid_h = static_cast<int>(H);
  in.grid_w = static_cast<int>(W);
  in.channels = static_cast<int>(C);
  in.ego_utility = std::span<const float>(utility.data_ptr<float>(), plane);
  in.frame_key = comm::frame_key(frame);
  for (std::int64_t i = 1; i < N; ++i) {
    const auto& link = links[static_cast<std::size_t>(i - 1)];
    in.cavs.push_back({link.agent_id, link.rate_bps,
                       std::span<const float>(utility.data_ptr<float>() + i * plane, plane),
                       std::span<const float>(features.data_ptr<float>() + i * volume, volume)});
  }
  auto keep = torch::zeros({N, H, W}, torch::kBool);
  keep[0].fill_(true);
  if (N == 1) {
    comm::SelectionResult empty;
    empty.policy = sharing_.policy;
    empty.budget_s = sharing_.budget_ms * 1e-3;
    last_ = comm::selection_record(empty, {});
    if (lp_bound_) last_["utility_lp_bound"] = 0.0;
    return keep.to(device);
  }
  const comm::SharedFrame shared = comm::share_features(in, sharing_);
  for (std::int64_t i = 1; i < N; ++i) {
    const comm::ReceivedCav& r = shared.received[static_cast<std::size_t>(i - 1)];
    keep[i].copy_(torch::from_blob(const_cast<std::uint8_t*>(r.mask.data()), {H, W}, torch::kUInt8)
                      .to(torch::kBool));
    // What the learner holds of CAV i is what it decoded (zeros outside S_i).
    features[i].copy_(torch::from_blob(const_cast<float*>(r.features.data()), {C, H, W}, torch::kFloat32));
  }
  maps.features = features.to(device, maps.features.scalar_type());
  last_ = comm::selection_record(shared.selection, links);
  if (lp_bound_) {
    last_["utility_lp_bound"] = std::isfinite(sharing_.budget_ms)
                                    ? comm::lp_upper_bound(comm::build_instance(in, sharing_))
                                    : shared.selection.utility_available;
  }
  // A cell is sent whole; its grids outside the CAV's coverage carry zeros and are not fused.
  return keep.to(device).logical_and(maps.valid);
}

}  // namespace lde::nn
