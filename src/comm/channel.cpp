#include "lde/comm/channel.hpp"

#include <cmath>
#include <limits>

#include "lde/core/error.hpp"

namespace lde::comm {

namespace {

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

void require(bool ok, const char* key, const char* reason) {
  if (!ok) throw ConfigError("", key, reason);
}

}  // namespace

void validate(const ChannelOptions& o) {
  require(std::isfinite(o.bandwidth_hz) && o.bandwidth_hz > 0, "channel.bandwidth_hz",
          "must be a finite value > 0");
  require(std::isfinite(o.tx_power_w) && o.tx_power_w > 0, "channel.tx_power_w",
          "must be a finite value > 0");
  require(std::isfinite(o.path_loss_exponent) && o.path_loss_exponent > 0,
          "channel.path_loss_exponent", "must be a finite value > 0");
  require(std::isfinite(o.noise_power_dbm), "channel.noise_power_dbm", "must be finite");
  require(std::isfinite(o.min_distance_m) && o.min_distance_m > 0, "channel.min_distance_m",
          "must be a finite value > 0");
}

double dbm_to_watt(double dbm) { return std::pow(10.0, (dbm - 30.0) / 10.0); }

double shannon_rate_bps(double distance_m, double fading_gain, const ChannelOptions& o) {
  if (!std::isfinite(distance_m) || distance_m < 0)
    throw DataError("", "distance_m", "must be a finite value >= 0");
  if (!std::isfinite(fading_gain) || fading_gain < 0)
    throw DataError("", "fading_gain", "must be a finite value >= 0");
  const double d = std::max(distance_m, o.min_distance_m);
  const double snr = o.tx_power_w * std::pow(d, -o.path_loss_exponent) * fading_gain /
                     dbm_to_watt(o.noise_power_dbm);
  return o.bandwidth_hz * std::log2(1.0 + snr);
}

std::uint64_t frame_key(std::string_view sequence, int index) {
  std::uint64_t h = 0xcbf29ce484222325ULL;  // FNV-1a offset basis
  for (unsigned char c : sequence) {
    h ^= c;
    h *= 0x100000001b3ULL;  // FNV prime
  }
  return splitmix64(h ^ splitmix64(static_cast<std::uint64_t>(static_cast<std::uint32_t>(index))));
}

std::uint64_t frame_key(const core::Frame& frame) { return frame_key(frame.sequence, frame.index); }

double rayleigh_fading_gain(std::uint64_t seed, std::uint64_t key, int agent_id) {
  const std::uint64_t x =
      splitmix64(seed ^ splitmix64(key ^ splitmix64(static_cast<std::uint64_t>(
                                             static_cast<std::uint32_t>(agent_id)))));
  // 53 random bits to u in (0, 1): never 0 (log) and never 1 (a zero gain would be an outage).
  const double u = (static_cast<double>(x >> 11) + 0.5) * 0x1.0p-53;
  return -std::log(u);  // Exp(1) by inversion
}

LinkState link_state(const Eigen::Isometry3d& T_world_from_learner,
                     const Eigen::Isometry3d& T_world_from_cav, int agent_id, std::uint64_t key,
                     const ChannelOptions& options) {
  LinkState s;
  s.agent_id = agent_id;
  s.distance_m = (T_world_from_cav.translation() - T_world_from_learner.translation()).norm();
  if (!std::isfinite(s.distance_m))
    throw DataError("", "agents[" + std::to_string(agent_id) + "].T_world_from_sensor",
                    "pose is not finite");
  s.fading_gain = options.rayleigh_fading ? rayleigh_fading_gain(options.seed, key, agent_id) : 1.0;
  s.rate_bps = shannon_rate_bps(s.distance_m, s.fading_gain, options);
  return s;
}

std::vector<LinkState> frame_links(const core::Frame& frame, const ChannelOptions& options) {
  validate(options);
  std::vector<LinkState> links;
  if (frame.agents.size() < 2) return links;
  const std::uint64_t key = frame_key(frame);
  const auto& learner = frame.agents.front();
  for (std::size_t a = 1; a < frame.agents.size(); ++a) {
    links.push_back(link_state(learner.T_world_from_sensor, frame.agents[a].T_world_from_sensor,
                               frame.agents[a].id, key, options));
  }
  return links;
}

}  // namespace lde::comm
