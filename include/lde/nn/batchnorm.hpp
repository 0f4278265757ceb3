#pragma once
// BatchNorm statistics as an exact average (AdaBN, Li et al. 2016; DESIGN §10 `adabn`).

#include <torch/torch.h>

namespace lde::nn {

/// Resets the running statistics of every BatchNorm1d/2d in `module` and sets its momentum to
/// None, so the following forward passes in train mode accumulate the exact mean and variance of
/// everything they see (a cumulative average) instead of an exponential one. Run the data through
/// the model in train mode without gradients, then switch to eval. The momentum stays None (a
/// later training run should reload the model). Returns the number of BatchNorm layers reset.
int reset_batchnorm_to_cumulative(torch::nn::Module& module);

}  // namespace lde::nn
