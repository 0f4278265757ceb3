// pretrained: no adaptation — the source detector as it is; the tables' lower reference.
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class Pretrained final : public AdaptMethod {
 public:
  Pretrained()
      : AdaptMethod("pretrained", "no adaptation: the source detector as it is",
                    {.fine_tunes = false, .role = MethodTraits::Role::lower}) {}
};

}  // namespace

std::unique_ptr<AdaptMethod> make_pretrained() { return std::make_unique<Pretrained>(); }

}  // namespace lde::adapt::methods
