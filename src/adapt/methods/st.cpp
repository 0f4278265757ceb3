// st: self-training on the learner's own predictions (ST3D-style): the source detector's boxes
// above st_positive are labels, the band [st_ignore, st_positive) is ignored by the target
// assigner, and the labels are regenerated from the current model every st_regenerate_every epochs.
#include <filesystem>
#include <optional>

#include "common.hpp"
#include "lde/core/error.hpp"
#include "lde/nn/detector.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

namespace fs = std::filesystem;

fs::path with_suffix(const fs::path& out, const std::string& suffix) {
  auto p = out;
  p.replace_extension(suffix);
  return p;
}

/// The target frames with the labels of the latest regeneration. The labels of epochs [0, every)
/// are the source model's (inputs.labels, made again by a resumed run: deterministic); later ones
/// are regenerated at the first step of their epoch and kept in OUT.st.json, the previous
/// regeneration in OUT.st.prev.json: a kill after the new file is written but before the next
/// checkpoint resumes with the previous one.
class SelfTraining final : public detail::TargetFineTuning {
 public:
  SelfTraining(const AdaptMethod& method, const RunContext& run)
      : TargetFineTuning(method, run), run_(run), adaptation_(run.adaptation) {}

  double begin_epoch(const nn::EpochEvent& ev) override {
    const AdaptInputs& in = run_.inputs;
    const AdaptOptions& o = options_;
    const std::int64_t g = ev.epoch - ev.epoch % o.st_regenerate_every;
    if (generated_at_ != g) {
      const fs::path st_path = with_suffix(in.out, ".st.json");
      const fs::path prev_path = with_suffix(in.out, ".st.prev.json");
      if (g == 0 && in.labels) {
        frames_.set_labels(*in.labels);
      } else if (ev.epoch == g && ev.step_in_epoch == 0) {
        log().info("st: regenerating the labels from the current model (epoch {})", ev.epoch + 1);
        nn::Detector det(detail::as_pointpillars(ev.model), o.device);
        LabelSet st =
            self_training_labels(det, *in.target, adaptation_, o.st_labels, o.show_progress);
        ev.model->train();
        st.provenance = {{"method", "st"}, {"regenerated_at_epoch", g}};
        std::error_code ec;
        if (fs::exists(st_path)) fs::rename(st_path, prev_path, ec);
        write_label_set(st, st_path);
        frames_.set_labels(st);
      } else {
        std::optional<LabelSet> found;
        for (const auto& p : {st_path, prev_path}) {
          if (!fs::exists(p)) continue;
          LabelSet st = read_label_set(p);
          if (st.provenance.value("regenerated_at_epoch", std::int64_t{-1}) == g) {
            found = std::move(st);
            break;
          }
        }
        if (!found) {
          throw DataError(st_path.string(), "provenance.regenerated_at_epoch",
                          "--resume: neither it nor " + prev_path.filename().string() +
                              " holds the self-training labels of epoch " + std::to_string(g + 1));
        }
        frames_.set_labels(*found);
      }
      generated_at_ = g;
    }
    return TargetFineTuning::begin_epoch(ev);
  }

 private:
  const RunContext& run_;
  std::vector<std::size_t> adaptation_;
  std::int64_t generated_at_ = -1;
};

class St final : public AdaptMethod {
 public:
  St()
      : AdaptMethod(
            "st",
            "self-training on the learner's own predictions, regenerated every 2 epochs (ST3D)",
            {.target_labels = true, .learner_model = true}) {}
  LabelSet make_labels(const LabelRequest& r) const override {
    return detail::own_prediction_labels(*this, r);
  }
  std::unique_ptr<FineTuning> fine_tuning(const RunContext& run) const override {
    return std::make_unique<SelfTraining>(*this, run);
  }
  /// Without a label set it makes its first labels from the model at epoch 1.
  void check_inputs(const AdaptInputs&) const override {}
  void record_options(nlohmann::ordered_json& options, const AdaptOptions& o) const override {
    options["st_regenerate_every"] = o.st_regenerate_every;
  }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_st() { return std::make_unique<St>(); }

}  // namespace lde::adapt::methods
