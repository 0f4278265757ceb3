#pragma once
// The feature-sharing planner (comm, docs/sharing.md) between the CP model's encode() and fuse():
// per frame it computes every CAV's link (eq. 3), hands the utility maps and features to
// comm::share_features (plan under T, encode, decode), puts what the learner received back into
// the maps (the decoded features: exact for fp32, fp16-rounded for fp16) and returns the keep
// masks S_i. Every frame's accounting (rate, bytes, cells, latency, utility per CAV) is kept for
// the detections file, where `lde eval` summarises it beside the AP.

#include <nlohmann/json.hpp>

#include "lde/comm/channel.hpp"
#include "lde/comm/record.hpp"
#include "lde/comm/sharing.hpp"
#include "lde/nn/cp_model.hpp"

namespace lde::nn {

class FeatureSharing {
 public:
  /// Validates both option sets (ConfigError naming the key). With `lp_bound` every record also
  /// holds the LP-relaxation upper bound of problem (5) on the frame's maps
  /// ("utility_lp_bound", comm::lp_upper_bound; = utility_available for T = ∞): the optimality
  /// gap of the policy measured on real utility maps.
  FeatureSharing(comm::SharingOptions sharing, comm::ChannelOptions channel, bool lp_bound = false);

  /// The SharingHook: keep masks N×H'×W' (row 0 = learner, all true); replaces maps.features of
  /// every CAV by what it decoded. Records the frame (last_record()).
  torch::Tensor operator()(const core::Frame& frame, AgentMaps& maps);
  SharingHook hook() {
    return [this](const core::Frame& f, AgentMaps& m) { return (*this)(f, m); };
  }

  /// The accounting of the last frame planned (comm::selection_record).
  const nlohmann::json& last_record() const { return last_; }
  /// The options as recorded in the detections file ("sharing" at the top level).
  nlohmann::json options_json() const;

  const comm::SharingOptions& sharing() const { return sharing_; }
  const comm::ChannelOptions& channel() const { return channel_; }

 private:
  comm::SharingOptions sharing_;
  comm::ChannelOptions channel_;
  bool lp_bound_ = false;
  nlohmann::json last_;
};

}  // namespace lde::nn
