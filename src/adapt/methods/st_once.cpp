// st-once: one round of pseudo-labelling — the source detector's own predictions, with self-
// training's thresholds, as a fixed label set for every epoch (st without its regeneration). The
// worked example of docs/methods.md#adding-a-method: a method is this file, one line in
// registry.cpp and one test.
#include "common.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class StOnce final : public AdaptMethod {
 public:
  StOnce()
      : AdaptMethod("st-once", "the source detector's own predictions as fixed labels",
                    {.target_labels = true, .learner_model = true}) {}
  LabelSet make_labels(const LabelRequest& r) const override {
    return detail::own_prediction_labels(*this, r);
  }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_st_once() { return std::make_unique<StOnce>(); }

}  // namespace lde::adapt::methods
