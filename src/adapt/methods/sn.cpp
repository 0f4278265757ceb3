// sn: statistical normalisation (Wang et al. 2020): the source frames with every ground-truth box
// resized by the target − source mean vehicle size and the points inside moved with it; the
// detector is fine-tuned on them (it sees no target frame).
#include "common.hpp"
#include "lde/core/error.hpp"
#include "lde/labels/baseline_json.hpp"
#include "lde/labels/stat_norm.hpp"
#include "lde/sim/presets.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

/// The target domain's mean vehicle size: given, or the simulator preset's statistics.
std::array<double, 3> target_mean_size(const core::Dataset& target, const AdaptOptions& o) {
  if (o.target_mean_lwh_m) return *o.target_mean_lwh_m;
  const std::string domain = target.info().domain;
  for (const auto& name : sim::preset_names()) {
    if (name == domain) return sim::mean_vehicle_size(sim::preset(name));
  }
  throw UsageError("--method sn: the target domain '" + domain +
                   "' has no size statistics here; give them with --target-size L,W,H");
}

class NormalizedSource final : public FineTuning, public nn::SampleSource {
 public:
  explicit NormalizedSource(const RunContext& run) : range_(run.inputs.source->info().bev_range) {
    const AdaptInputs& in = run.inputs;
    const AdaptOptions& o = run.options;
    const auto indices = core::split_indices(*in.source, o.source_split, o.source_limit);
    const std::array<double, 3> target_mean = target_mean_size(*in.target, o);
    const auto frames = detail::cache_frames(*in.source, indices, "source frames", o.show_progress);
    std::vector<core::Box3D> all;
    for (const auto& f : frames) all.insert(all.end(), f.gt.begin(), f.gt.end());
    if (all.empty())
      throw DataError(in.source->info().name, "train",
                      "SN: the source split has no labelled vehicle");
    const Eigen::Vector3d src = labels::mean_size_lwh(all);
    labels::StatNormOptions so;
    so.delta_l_m = target_mean[0] - src.x();
    so.delta_w_m = target_mean[1] - src.y();
    so.delta_h_m = target_mean[2] - src.z();
    nlohmann::ordered_json record{
        {"source_mean_lwh_m", {src.x(), src.y(), src.z()}},
        {"target_mean_lwh_m", {target_mean[0], target_mean[1], target_mean[2]}},
        {"delta_lwh_m", {so.delta_l_m, so.delta_w_m, so.delta_h_m}},
        {"options", labels::to_json(so)},
        {"source_frames", frames.size()}};
    log().info(
        "sn: source mean {:.2f} x {:.2f} x {:.2f} m, target {:.2f} x {:.2f} x {:.2f} m: boxes and "
        "their "
        "points resized by {:+.2f} / {:+.2f} / {:+.2f} m",
        src.x(), src.y(), src.z(), target_mean[0], target_mean[1], target_mean[2], so.delta_l_m,
        so.delta_w_m, so.delta_h_m);
    samples_.reserve(frames.size());
    for (const auto& f : frames) {
      labels::StatNormResult r;
      try {
        r = labels::normalize_sizes(f.gt, f.cloud, so);
      } catch (const DataError& e) {
        throw DataError(in.source->info().name,
                        detail::frame_key(f.sequence, f.index) + "." + e.field(), e.what());
      }
      nn::TrainSample s;
      s.cloud = std::move(r.cloud);
      s.boxes = std::move(r.boxes);
      s.key = detail::frame_key(f.sequence, f.index);
      boxes_ += s.boxes.size();
      samples_.push_back(std::move(s));
    }
    record["source"] = in.source_name;
    record["source_split"] = o.source_split;
    run.record["sn"] = record;
  }

  const nn::SampleSource& samples() const override { return *this; }
  core::BevRange range() const override { return range_; }
  double begin_epoch(const nn::EpochEvent&) override { return 0; }
  std::pair<std::size_t, std::size_t> counts() const override { return {boxes_, 0}; }

  std::size_t size() const override { return samples_.size(); }
  nn::TrainSample sample(std::size_t i) const override { return samples_.at(i); }

 private:
  core::BevRange range_;
  std::vector<nn::TrainSample> samples_;
  std::size_t boxes_ = 0;
};

class Sn final : public AdaptMethod {
 public:
  Sn()
      : AdaptMethod(
            "sn",
            "fine-tuning on source data whose boxes are resized to the target's mean size (SN)",
            {.source_data = true}) {}
  std::unique_ptr<FineTuning> fine_tuning(const RunContext& run) const override {
    return std::make_unique<NormalizedSource>(run);
  }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_sn() { return std::make_unique<Sn>(); }

}  // namespace lde::adapt::methods
