#include "workspace.hpp"

#include "lde/core/digest.hpp"
#include "lde/data/open.hpp"

namespace lde::experiment {

Workspace::Workspace(const ExperimentConfig& c, const RunOptions& o)
    : config(c), options(o), store(o.out / "store"), t0_(std::chrono::steady_clock::now()) {
  profile = nn::load_profile(c.profile);
  profile_digest = pipeline::stage_key(nlohmann::ordered_json(nn::to_yaml(profile)));
}

const core::Dataset& Workspace::dataset(int stage) {
  auto it = datasets_.find(stage);
  if (it == datasets_.end()) {
    const pipeline::Stage& s = plan[stage];
    it = datasets_.emplace(stage, data::open_dataset((store.dir(s.kind, s.key) / "data").string()))
             .first;
  }
  return *it->second;
}

std::filesystem::path Workspace::artefact(int stage, const char* file) const {
  const pipeline::Stage& s = plan[stage];
  return s.shipped.empty() ? store.dir(s.kind, s.key) / file : s.shipped;
}

double Workspace::elapsed() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
}

double Workspace::remaining_s() const {
  if (options.max_seconds <= 0) return 0;
  const double left = options.max_seconds - elapsed();
  if (left <= 0) throw pipeline::Stopped{"time box"};
  return left;
}

void Workspace::stopped_if(nn::StopReason r) const {
  if (r == nn::StopReason::time_box) throw pipeline::Stopped{"time box"};
  if (r == nn::StopReason::stop_requested) throw pipeline::Stopped{"interrupted"};
}

}  // namespace lde::experiment
