#include "lde/sim/sim_dataset.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>

#include "lde/core/error.hpp"
#include "lde/sim/lidar.hpp"
#include "lde/sim/rng.hpp"

namespace lde::sim {
namespace {

constexpr std::size_t kCachedSequences = 4;  // sequence worlds kept (frames are read in order)
constexpr double kCullMargin_m = 10.0;  // actors this far past every agent's range are left out
constexpr double kPi = 3.14159265358979323846;
constexpr int kMaxSequences = 100000;
// 5 s at 10 Hz. Traffic drives in straight lines (≤ 13 m/s); over 5 s the agents stay on the road
// grid (60 sequences per preset: 1 of 563 agents ends just past the outermost road), over 10 s
// CAVs of the smaller v2xsim towns leave it (13 of 559).
constexpr int kMaxFramesPerSequence = 50;

}  // namespace

struct SimDataset::StaticScene {
  std::unique_ptr<RayScene> scene;
};

SimOptions default_options(const std::string& name, std::uint64_t seed) {
  const Preset& p = preset(name);  // validates the name
  SimOptions o;
  o.preset = p.name;
  o.seed = seed;
  o.sequences = p.name == "source" ? 40 : 30;
  o.frames_per_sequence = 25;
  return o;
}

SimOptions parse_sim_spec(const std::string& spec) {
  const std::string prefix = "sim:";
  if (spec.rfind(prefix, 0) != 0)
    throw UsageError("'" + spec + "' is not a sim:PRESET[:SEED] spec");
  const std::string rest = spec.substr(prefix.size());
  const auto colon = rest.find(':');
  const std::string name = rest.substr(0, colon);
  std::uint64_t seed = 0;
  if (colon != std::string::npos) {
    const std::string s = rest.substr(colon + 1);
    const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), seed);
    if (s.empty() || ec != std::errc() || ptr != s.data() + s.size())
      throw UsageError("'" + spec +
                       "': the seed must be a non-negative integer (sim:PRESET[:SEED])");
  }
  return default_options(name, seed);
}

SimDataset::SimDataset(SimOptions options) : options_(std::move(options)) {
  preset_ = &sim::preset(options_.preset);
  if (options_.sequences <= 0)
    throw UsageError(fmt::format("simulator: sequences must be > 0 (got {})", options_.sequences));
  if (options_.frames_per_sequence <= 0)
    throw UsageError(fmt::format("simulator: frames per sequence must be > 0 (got {})",
                                 options_.frames_per_sequence));
  if (options_.sequences > kMaxSequences)
    throw UsageError(fmt::format("simulator: at most {} sequences (got {})", kMaxSequences,
                                 options_.sequences));
  if (options_.frames_per_sequence > kMaxFramesPerSequence)
    throw UsageError(fmt::format(
        "simulator: at most {} frames per sequence (got {}): the traffic drives in straight lines "
        "and would leave the town; use more sequences",
        kMaxFramesPerSequence, options_.frames_per_sequence));
  if (options_.threads < 0)
    throw UsageError(fmt::format("simulator: threads must be >= 0 (got {})", options_.threads));
  sequence_split_ = core::split_of_sequences(static_cast<std::size_t>(options_.sequences));
}

SimDataset::~SimDataset() = default;

core::DatasetInfo SimDataset::info() const {
  return {fmt::format("sim:{}:{}", preset_->name, options_.seed), preset_->name,
          preset_->bev_range};
}

std::size_t SimDataset::size() const {
  return static_cast<std::size_t>(options_.sequences) * options_.frames_per_sequence;
}

std::vector<std::string> SimDataset::split_names() const {
  std::vector<std::string> out;
  for (const auto& s : core::standard_splits())
    if (std::find(sequence_split_.begin(), sequence_split_.end(), s) != sequence_split_.end())
      out.push_back(s);
  return out;
}

std::vector<std::size_t> SimDataset::split_indices(const std::string& name) const {
  const auto& known = core::standard_splits();
  if (std::find(known.begin(), known.end(), name) == known.end())
    throw UsageError("unknown split '" + name + "' (train/adaptation, val, test, all)");
  std::vector<std::size_t> out;
  const auto F = static_cast<std::size_t>(options_.frames_per_sequence);
  for (std::size_t s = 0; s < sequence_split_.size(); ++s)
    if (sequence_split_[s] == name)
      for (std::size_t f = 0; f < F; ++f) out.push_back(s * F + f);
  return out;
}

std::vector<std::pair<std::string, std::string>> SimDataset::attributes() const {
  return {{"generator", "lde-sim"},
          {"preset", preset_->name},
          {"seed", std::to_string(options_.seed)},
          {"sequences", std::to_string(options_.sequences)},
          {"frames_per_sequence", std::to_string(options_.frames_per_sequence)},
          {"noise", options_.noise ? "true" : "false"}};
}

SimDataset::CacheEntry SimDataset::cached(int s) const {
  {
    std::lock_guard lock(mutex_);
    for (auto it = cache_.begin(); it != cache_.end(); ++it) {
      if (it->sequence == s) {
        cache_.splice(cache_.begin(), cache_, it);
        return cache_.front();
      }
    }
  }
  // Built outside the lock so that threads working on other sequences are not held up; two
  // threads building the same sequence build the same thing.
  CacheEntry e;
  e.sequence = s;
  const double duration = options_.frames_per_sequence / kFrameRateHz;
  auto world =
      std::make_shared<SequenceWorld>(generate_sequence(*preset_, options_.seed, s, duration));
  auto scene = std::make_shared<StaticScene>();
  scene->scene = std::make_unique<RayScene>(std::vector<TriangleMesh>{world->static_mesh});
  e.world = std::move(world);
  e.scene = std::move(scene);
  std::lock_guard lock(mutex_);
  cache_.push_front(e);
  while (cache_.size() > kCachedSequences) cache_.pop_back();
  return e;
}

std::shared_ptr<const SequenceWorld> SimDataset::sequence(int s) const {
  if (s < 0 || s >= options_.sequences)
    throw UsageError(
        fmt::format("simulator: sequence {} out of range [0, {})", s, options_.sequences));
  return cached(s).world;
}

namespace {

std::vector<int> actors_in_frame(const SequenceWorld& w, double t) {
  std::vector<std::pair<Eigen::Vector2d, double>> eyes;
  for (int a = 0; a < static_cast<int>(w.agents.size()); ++a)
    eyes.emplace_back(w.sensor_pose(a, t).translation().head<2>(),
                      w.agents[a].lidar.range_m + kCullMargin_m);
  std::vector<int> out;
  for (int i = 0; i < static_cast<int>(w.actors.size()); ++i) {
    const Eigen::Vector2d c = w.actors[i].start + w.actors[i].velocity * t;
    for (const auto& [p, r] : eyes) {
      if ((c - p).squaredNorm() <= r * r) {
        out.push_back(i);
        break;
      }
    }
  }
  return out;
}

}  // namespace

FrameWorld SimDataset::frame_world(std::size_t i) const {
  if (i >= size())
    throw UsageError(fmt::format("simulator: frame {} out of range [0, {})", i, size()));
  const int s = static_cast<int>(i / options_.frames_per_sequence);
  const int f = static_cast<int>(i % options_.frames_per_sequence);
  FrameWorld fw;
  fw.world = cached(s).world;
  fw.time_s = f / kFrameRateHz;
  fw.actors = actors_in_frame(*fw.world, fw.time_s);
  return fw;
}

core::Frame SimDataset::frame(std::size_t i) const {
  if (i >= size())
    throw UsageError(fmt::format("simulator: frame {} out of range [0, {})", i, size()));
  const int s = static_cast<int>(i / options_.frames_per_sequence);
  const int f = static_cast<int>(i % options_.frames_per_sequence);
  const CacheEntry entry = cached(s);
  const SequenceWorld& w = *entry.world;
  const double t = f / kFrameRateHz;
  const std::vector<int> ids = actors_in_frame(w, t);

  // The moving part of the scene: one geometry per actor, in world coordinates.
  std::vector<TriangleMesh> dynamic(ids.size());
  for (std::size_t k = 0; k < ids.size(); ++k) {
    const Actor& a = w.actors[ids[k]];
    dynamic[k].append(*a.mesh, Eigen::Affine3f(a.pose(t).cast<float>().matrix()));
  }
  const RayScene scene(dynamic, entry.scene->scene.get());

  core::Frame out;
  out.sequence = w.name;
  out.index = f;
  out.timestamp_s = t;
  std::vector<std::vector<std::uint32_t>> hits;
  for (int a = 0; a < static_cast<int>(w.agents.size()); ++a) {
    const AgentSpec& spec = w.agents[a];
    const Eigen::Isometry3d T_true = w.sensor_pose(a, t);
    ScanOptions so;
    so.threads = options_.threads;
    so.noise = options_.noise;
    if (spec.actor >= 0) {
      const auto it = std::find(ids.begin(), ids.end(), spec.actor);
      if (it != ids.end()) so.exclude_geometry = static_cast<int>(it - ids.begin());
    }
    const std::uint64_t seed =
        derive_seed({w.seed, 3, static_cast<std::uint64_t>(f), static_cast<std::uint64_t>(a)});
    ScanResult r = scan(scene, spec.lidar, T_true, seed, so);
    core::AgentFrame af;
    af.id = a;
    af.kind = spec.kind;
    af.lidar = spec.lidar;
    af.cloud = std::move(r.cloud);
    af.T_world_from_sensor = T_true;
    if (a > 0 && options_.noise &&
        (preset_->pose_noise_xy_m > 0 || preset_->pose_noise_yaw_deg > 0)) {
      // The broadcast pose of the other agents is noisy (calibration / localisation error).
      Rng rng(
          derive_seed({w.seed, 4, static_cast<std::uint64_t>(f), static_cast<std::uint64_t>(a)}));
      const double dx = rng.normal(0.0, preset_->pose_noise_xy_m);
      const double dy = rng.normal(0.0, preset_->pose_noise_xy_m);
      const double dyaw = rng.normal(0.0, preset_->pose_noise_yaw_deg * kPi / 180.0);
      Eigen::Isometry3d noise = Eigen::Isometry3d::Identity();
      noise.translation() = Eigen::Vector3d(dx, dy, 0);
      noise.linear() = Eigen::AngleAxisd(dyaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      // Rotate about the sensor position, then shift.
      Eigen::Isometry3d T = T_true;
      T.linear() = noise.linear() * T_true.linear();
      T.translation() += noise.translation();
      af.T_world_from_sensor = T;
    }
    if (spec.kind == core::AgentKind::infrastructure && preset_->rsu_virtual_mount_m > 0) {
      // Cast from the mast, written in the virtual LiDAR frame (Preset::rsu_virtual_mount_m).
      const double drop = spec.lidar.mount_height_m - preset_->rsu_virtual_mount_m;
      const auto dz = static_cast<float>(drop);
      for (std::size_t k = 0; k < af.cloud.size(); ++k) af.cloud.xyzi[4 * k + 2] += dz;
      af.T_world_from_sensor = af.T_world_from_sensor * Eigen::Translation3d(0.0, 0.0, -drop);
    }
    if (spec.actor >= 0) af.box_world = w.actors[spec.actor].box(t);
    out.agents.push_back(std::move(af));
    hits.push_back(std::move(r.hits));
  }
  const int learner_actor = w.agents[0].actor;
  for (std::size_t k = 0; k < ids.size(); ++k) {
    if (ids[k] == learner_actor) continue;  // the learner's own body is not an object
    const Actor& a = w.actors[ids[k]];
    core::Object o;
    o.id = a.id;
    o.cls = a.cls;
    o.type = a.type;
    o.box_world = a.box(t);
    o.points_per_agent.resize(w.agents.size());
    for (std::size_t ag = 0; ag < w.agents.size(); ++ag) o.points_per_agent[ag] = hits[ag][k];
    out.objects.push_back(std::move(o));
  }
  return out;
}

}  // namespace lde::sim
