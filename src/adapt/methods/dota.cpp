// dota: DOtA (simplified; docs/methods.md): the connected agents' own broadcast boxes plus the
// learner's preliminary detections, each kept when the multi-scale point test over every agent's
// scan passes (quality as loss weight); the rejected ones are ignored by the target assigner.
#include "lde/labels/dota.hpp"

#include "common.hpp"
#include "lde/core/progress.hpp"
#include "lde/labels/baseline_json.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class Dota final : public AdaptMethod {
 public:
  Dota()
      : AdaptMethod("dota",
                    "the other agents' broadcast boxes + the learner's detections passing DOtA's "
                    "point test",
                    {.target_labels = true, .learner_model = true}) {}
  LabelSet make_labels(const LabelRequest& r) const override {
    const LabelInputs& in = r.inputs;
    const labels::DotaOptions& o = r.options.dota;
    labels::validate(o);
    r.provenance["source"] =
        "the other agents' broadcast boxes + the learner's detections passing MBE (DOtA, "
        "simplified)";
    r.provenance["options"] = {{"dota", labels::to_json(o)}};
    const io::DetectionSet det =
        detail::learner_detections(r, name(), "the preliminary detections");
    std::size_t kept = 0, rejected = 0, broadcast = 0;
    Progress progress("dota labels", r.indices.size(),
                      ProgressOptions{in.show_progress ? ProgressOptions::Mode::automatic
                                                       : ProgressOptions::Mode::silent});
    LabelSet out;
    for (const std::size_t i : r.indices) {
      const core::Frame frame = in.dataset->frame(i);
      std::vector<core::Box3D> boxes;
      std::vector<float> scores;
      if (const io::FrameDetections* fd = det.find(frame.sequence, frame.index)) {
        for (const auto& d : fd->boxes) {
          boxes.push_back(d.box);
          scores.push_back(static_cast<float>(d.score.value_or(1.0)));
        }
      }
      const auto scans = labels::learner_frame_scans(frame, o);
      const auto agent_boxes = labels::broadcast_boxes(frame);
      FrameLabels fl{frame.sequence, frame.index, {}};
      for (const auto& l : labels::dota_pseudo_labels(agent_boxes, boxes, scores, scans, o)) {
        // DOtA trains on the labels that pass and keeps the rejected ones apart: ignored here.
        fl.labels.push_back(Label{l.box, static_cast<float>(l.detector_score),
                                  static_cast<float>(l.quality), !l.kept});
        broadcast += l.source == labels::DotaSource::broadcast;
        (l.kept ? kept : rejected) += 1;
      }
      out.frames.push_back(std::move(fl));
      progress.advance();
    }
    r.provenance["counts"] = {
        {"broadcast", broadcast}, {"kept", kept}, {"rejected_ignored", rejected}};
    return out;
  }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_dota() { return std::make_unique<Dota>(); }

}  // namespace lde::adapt::methods
