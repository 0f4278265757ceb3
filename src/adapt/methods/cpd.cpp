// cpd: commonsense prototypes (Wu et al. 2024, simplified; docs/methods.md): boxes fitted to
// clusters of the learner's own cloud, scored by CSS, refined towards prototypes built over the
// whole split; CSS is each label's score and loss weight.
#include "lde/labels/cpd.hpp"

#include "common.hpp"
#include "lde/core/progress.hpp"
#include "lde/labels/baseline_json.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class Cpd final : public AdaptMethod {
 public:
  Cpd()
      : AdaptMethod("cpd", "commonsense-prototype boxes from the learner's own cloud (CPD)",
                    {.target_labels = true}) {}
  LabelSet make_labels(const LabelRequest& r) const override {
    const LabelInputs& in = r.inputs;
    const labels::CpdOptions& o = r.options.cpd;
    labels::validate(o);
    r.provenance["source"] = "commonsense prototypes on the learner's own cloud (CPD, simplified)";
    r.provenance["options"] = {{"cpd", labels::to_json(o)}};
    // Candidates per frame, prototypes over the whole split (CPD builds them from the dataset),
    // then every frame's refinement.
    std::vector<std::pair<std::string, int>> keys;
    std::vector<labels::CpdCandidates> frames;
    {
      Progress progress("cpd candidates", r.indices.size(),
                        ProgressOptions{in.show_progress ? ProgressOptions::Mode::automatic
                                                         : ProgressOptions::Mode::silent});
      for (const std::size_t i : r.indices) {
        const core::Frame frame = in.dataset->frame(i);
        keys.emplace_back(frame.sequence, frame.index);
        frames.push_back(labels::cpd_candidates(frame.learner().cloud, o));
        progress.advance();
      }
    }
    std::vector<labels::CpdCandidate> all;
    for (const auto& f : frames) all.insert(all.end(), f.candidates.begin(), f.candidates.end());
    const labels::CpdPrototypes protos = labels::cpd_prototypes(all, o);
    r.provenance["prototypes"] = protos.lwh.size();
    LabelSet out;
    for (std::size_t k = 0; k < frames.size(); ++k) {
      FrameLabels fl{keys[k].first, keys[k].second, {}};
      for (const auto& l : labels::cpd_refine(frames[k], protos, o)) {
        fl.labels.push_back(
            Label{l.box, static_cast<float>(l.css), static_cast<float>(l.weight), false});
      }
      out.frames.push_back(std::move(fl));
    }
    return out;
  }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_cpd() { return std::make_unique<Cpd>(); }

}  // namespace lde::adapt::methods
