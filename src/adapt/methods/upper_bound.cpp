// upper-bound: supervised fine-tuning on the target ground truth (the learner's own, as it is
// evaluated: docs/evaluation.md); the tables' upper reference.
#include "common.hpp"
#include "lde/eval/ground_truth.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class UpperBound final : public AdaptMethod {
 public:
  UpperBound()
      : AdaptMethod("upper-bound", "supervised fine-tuning on the target ground truth",
                    {.target_labels = true, .role = MethodTraits::Role::upper}) {}
  LabelSet make_labels(const LabelRequest& r) const override {
    r.provenance["source"] = "ground truth (learner's own, docs/evaluation.md)";
    r.provenance["options"] = {{"gt_min_points", r.options.gt_min_points}};
    eval::GroundTruthOptions gt;
    gt.min_points = r.options.gt_min_points;
    gt.range = r.inputs.dataset->info().bev_range;
    LabelSet out;
    for (const std::size_t i : r.indices) {
      const core::Frame frame = r.inputs.dataset->frame(i);
      FrameLabels f{frame.sequence, frame.index, {}};
      for (const auto& b : eval::learner_ground_truth(frame, gt)) f.labels.push_back(Label{b});
      out.frames.push_back(std::move(f));
    }
    return out;
  }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_upper_bound() { return std::make_unique<UpperBound>(); }

}  // namespace lde::adapt::methods
