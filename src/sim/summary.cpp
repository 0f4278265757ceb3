#include "lde/sim/summary.hpp"

#include <cmath>
#include <set>

namespace lde::sim {
namespace {

struct Accum {
  std::size_t n = 0;
  double s_l = 0, s_w = 0, s_h = 0, q_l = 0, q_w = 0, q_h = 0;
  void add(const core::Box3D& b) {
    ++n;
    s_l += b.l, s_w += b.w, s_h += b.h;
    q_l += b.l * b.l, q_w += b.w * b.w, q_h += b.h * b.h;
  }
  SizeStats stats() const {
    SizeStats s;
    s.count = n;
    if (n == 0) return s;
    const auto sd = [&](double sum, double sq) {
      const double m = sum / n;
      return std::sqrt(std::max(0.0, sq / n - m * m));
    };
    s.mean_l = s_l / n, s.mean_w = s_w / n, s.mean_h = s_h / n;
    s.sd_l = sd(s_l, q_l), s.sd_w = sd(s_w, q_w), s.sd_h = sd(s_h, q_h);
    return s;
  }
};

}  // namespace

SplitSummary summarize_split(const core::Dataset& dataset, const std::string& split,
                             const SummaryOptions& options) {
  std::vector<std::size_t> idx = dataset.split(split);
  if (options.max_frames > 0 && idx.size() > options.max_frames) {
    std::vector<std::size_t> sub;
    for (std::size_t k = 0; k < options.max_frames; ++k)
      sub.push_back(idx[k * idx.size() / options.max_frames]);
    idx = std::move(sub);
  }
  SplitSummary s;
  s.split = split;
  s.frames = idx.size();
  const core::BevRange range = dataset.info().bev_range;
  std::set<std::string> sequences;
  std::set<std::pair<std::string, int>> seen_objects;
  std::map<std::string, Accum> sizes;
  std::map<std::string, std::pair<double, std::size_t>> by_kind;
  double agents = 0, learner_pts = 0, other_pts = 0, other_n = 0;
  double vehicles = 0, pedestrians = 0, in_range = 0, by_learner = 0, by_any = 0;

  Progress progress("summarising " + split, idx.size(), options.progress);
  for (std::size_t i : idx) {
    const core::Frame f = dataset.frame(i);
    sequences.insert(f.sequence);
    agents += f.agents.size();
    for (std::size_t a = 0; a < f.agents.size(); ++a) {
      const double n = static_cast<double>(f.agents[a].cloud.size());
      if (a == 0)
        learner_pts += n;
      else
        other_pts += n, other_n += 1;
      auto& k = by_kind[std::string(core::to_string(f.agents[a].kind))];
      k.first += n;
      ++k.second;
    }
    const Eigen::Isometry3d T_learner_from_world = f.agents.empty()
                                                       ? Eigen::Isometry3d::Identity()
                                                       : f.learner().T_world_from_sensor.inverse();
    for (const auto& o : f.objects) {
      if (o.cls == core::ObjectClass::pedestrian) pedestrians += 1;
      if (o.cls != core::ObjectClass::vehicle) continue;
      vehicles += 1;
      if (seen_objects.emplace(f.sequence, o.id).second) {
        sizes["vehicle"].add(o.box_world);
        if (!o.type.empty()) sizes[o.type].add(o.box_world);
      }
      const Eigen::Vector3d c = T_learner_from_world * o.box_world.center();
      if (!range.contains(c.x(), c.y())) continue;
      in_range += 1;
      bool any = false;
      for (auto n : o.points_per_agent) any = any || n >= options.min_points;
      if (f.learner_points(o) >= options.min_points) by_learner += 1;
      if (any) by_any += 1;
    }
    progress.advance();
  }
  progress.finish();
  const double n = std::max<double>(1.0, static_cast<double>(idx.size()));
  s.sequences = sequences.size();
  s.agents_per_frame = agents / n;
  s.learner_points = learner_pts / n;
  s.other_points = other_n > 0 ? other_pts / other_n : 0.0;
  for (const auto& [k, v] : by_kind)
    s.points_by_kind[k] = v.first / std::max<std::size_t>(1, v.second);
  s.vehicles_per_frame = vehicles / n;
  s.pedestrians_per_frame = pedestrians / n;
  s.in_range = in_range / n;
  s.seen_by_learner = by_learner / n;
  s.seen_by_any = by_any / n;
  s.learner_over_any = by_any > 0 ? by_learner / by_any : 0.0;
  for (const auto& [k, a] : sizes) s.sizes[k] = a.stats();
  return s;
}

}  // namespace lde::sim
