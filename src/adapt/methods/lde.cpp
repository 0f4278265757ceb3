// lde and lde-full: the paper's method (§IV): CP boxes (score ≥ τ) through the greedy utility-gap
// planner under the budget T — lde-full with every feature shared — kept where the FoV filter says
// the learner can see them, trained easy labels first (the curriculum τ_c).
#include "common.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class Lde final : public AdaptMethod {
 public:
  Lde(std::string_view name, std::string_view summary, std::string_view sharing)
      : AdaptMethod(name, summary,
                    {.target_labels = true,
                     .cp_model = true,
                     .curriculum = true,
                     .sharing = sharing,
                     .fov_filter = true,
                     .role = MethodTraits::Role::ours}) {}
  LabelSet make_labels(const LabelRequest& r) const override { return detail::cp_labels(*this, r); }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_lde() {
  return std::make_unique<Lde>("lde", "LDE: greedy sharing under T, FoV filter, curriculum",
                               "greedy");
}
// No selection, no budget: greedy already sends every positive-gap cell at T = 300 ms here
// (docs/results.md).
std::unique_ptr<AdaptMethod> make_lde_full() {
  return std::make_unique<Lde>("lde-full", "LDE with every feature shared (no planner)", "all");
}

}  // namespace lde::adapt::methods
