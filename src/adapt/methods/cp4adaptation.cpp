// cp4adaptation: Where2comm's sharing under the same budget, the CP boxes (score ≥ τ) used directly
// as labels — no FoV filter, no curriculum.
#include "common.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class Cp4Adaptation final : public AdaptMethod {
 public:
  Cp4Adaptation()
      : AdaptMethod("cp4adaptation", "Where2comm CP boxes used directly as labels",
                    {.target_labels = true, .cp_model = true, .sharing = "where2comm"}) {}
  LabelSet make_labels(const LabelRequest& r) const override { return detail::cp_labels(*this, r); }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_cp4adaptation() { return std::make_unique<Cp4Adaptation>(); }

}  // namespace lde::adapt::methods
