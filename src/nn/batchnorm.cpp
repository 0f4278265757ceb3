#include "lde/nn/batchnorm.hpp"

namespace lde::nn {

int reset_batchnorm_to_cumulative(torch::nn::Module& module) {
  int n = 0;
  for (auto& m : module.modules(/*include_self=*/true)) {
    if (auto* bn1 = m->as<torch::nn::BatchNorm1dImpl>()) {
      bn1->options.momentum(c10::nullopt);
      bn1->reset_running_stats();
      ++n;
    } else if (auto* bn2 = m->as<torch::nn::BatchNorm2dImpl>()) {
      bn2->options.momentum(c10::nullopt);
      bn2->reset_running_stats();
      ++n;
    }
  }
  return n;
}

}  // namespace lde::nn
