#pragma once
// BatchNorm beyond LibTorch's module: statistics as an exact average (AdaBN, Li et al. 2016;
// `adabn` in docs/methods.md), and statistics over the ranks of a data-parallel run (SyncBN, as
// PyTorch's SyncBatchNorm, which has no CPU path there).

#include <functional>

#include <torch/torch.h>

namespace lde::nn {

class Distributed;  // lde/nn/distributed.hpp

/// BatchNorm statistics recomputed exactly: "precise BN" (Wu & Johnson 2021) on the training data,
/// AdaBN's estimate on another domain's. Resets the running statistics of every BatchNorm1d/2d in
/// `module`, calls `forward_all` (which runs the data through the module, in batches of the
/// training size) in train mode without gradients, so that the statistics become the average over
/// those batches, then restores each layer's momentum and the module's mode. Returns the number of
/// BatchNorm layers.
int recompute_batchnorm(torch::nn::Module& module, const std::function<void()>& forward_all);

/// Resets the running statistics of every BatchNorm1d/2d in `module` and sets its momentum to
/// None, so the following forward passes in train mode accumulate the exact mean and variance of
/// everything they see (a cumulative average) instead of an exponential one. Run the data through
/// the model in train mode without gradients, then switch to eval. The momentum stays None (a
/// later training run should reload the model). Returns the number of BatchNorm layers reset.
int reset_batchnorm_to_cumulative(torch::nn::Module& module);

/// While alive, every BatchNorm forward on this thread that goes through batch_norm() below and is
/// in train mode normalises by the mean and variance of the whole data-parallel batch: per channel,
/// the counts, sums and sums of squares of every rank, all-reduced (one collective), and in
/// backward the sums of the output gradient and of its product with the normalised input (one
/// more). The running statistics are updated from these global figures, so they are the same on
/// every rank. Every rank must then run the same BN layers in the same order (the same model), and
/// a rank with no elements in a layer (an empty frame) still takes part. Gradients of the BN
/// weight and bias stay this rank's own; Distributed::average_gradients averages them as the
/// others, which makes N ranks × batch b compute what one process computes with batch N·b.
class SyncBatchNormScope {
 public:
  explicit SyncBatchNormScope(Distributed& group);
  ~SyncBatchNormScope();
  SyncBatchNormScope(const SyncBatchNormScope&) = delete;
  SyncBatchNormScope& operator=(const SyncBatchNormScope&) = delete;

 private:
  Distributed* previous_;
};

/// Whether this thread is inside a SyncBatchNormScope.
[[nodiscard]] bool batch_norm_synced();

/// `bn`'s forward: through the ranks' statistics inside a SyncBatchNormScope in train mode, else
/// the module's own forward (eval mode, one process).
torch::Tensor batch_norm(torch::nn::BatchNorm1dImpl& bn, const torch::Tensor& x);
torch::Tensor batch_norm(torch::nn::BatchNorm2dImpl& bn, const torch::Tensor& x);

}  // namespace lde::nn
