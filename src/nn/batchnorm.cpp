#include "lde/nn/batchnorm.hpp"

#include <cstdint>
#include <vector>

#include "lde/core/error.hpp"
#include "lde/nn/distributed.hpp"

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

int recompute_batchnorm(torch::nn::Module& module, const std::function<void()>& forward_all) {
  std::vector<std::pair<torch::nn::BatchNormOptions*, c10::optional<double>>> momenta;
  for (auto& m : module.modules(/*include_self=*/true)) {
    if (auto* bn1 = m->as<torch::nn::BatchNorm1dImpl>()) momenta.emplace_back(&bn1->options, bn1->options.momentum());
    if (auto* bn2 = m->as<torch::nn::BatchNorm2dImpl>()) momenta.emplace_back(&bn2->options, bn2->options.momentum());
  }
  const bool was_training = module.is_training();
  const int n = reset_batchnorm_to_cumulative(module);
  module.train();
  {
    torch::NoGradGuard no_grad;
    forward_all();
  }
  for (auto& [options, momentum] : momenta) options->momentum(momentum);
  module.train(was_training);
  return n;
}

namespace {

// The group of the innermost SyncBatchNormScope on this thread (the training thread; the loader
// thread runs no model). Backward finds it in the autograd context, whatever thread runs it.
thread_local Distributed* t_group = nullptr;

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

/// Every dimension but the channels (dim 1): the ones BN reduces over.
std::vector<std::int64_t> reduced_dims(const torch::Tensor& x) {
  std::vector<std::int64_t> dims{0};
  for (std::int64_t d = 2; d < x.dim(); ++d) dims.push_back(d);
  return dims;
}

/// A per-channel vector shaped to broadcast against x (1×C, 1×C×1×1, ...).
torch::Tensor per_channel(const torch::Tensor& v, const torch::Tensor& x) {
  std::vector<std::int64_t> shape(static_cast<std::size_t>(x.dim()), 1);
  shape[1] = v.numel();
  return v.view(shape);
}

class SyncBatchNorm : public torch::autograd::Function<SyncBatchNorm> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& weight,
                               const torch::Tensor& bias, const torch::Tensor& running_mean,
                               const torch::Tensor& running_var, const torch::Tensor& batches,
                               double momentum, double eps, std::int64_t group_address) {
    auto* group = reinterpret_cast<Distributed*>(group_address);
    const std::int64_t c = x.size(1);
    const auto dims = reduced_dims(x);
    const double n_local = c > 0 ? static_cast<double>(x.numel() / c) : 0.0;
    // [Σx (C), Σx² (C), n] in double: a rank's sums from its own mean and variance (Welford in
    // LibTorch), so the global variance below loses nothing to cancellation.
    auto stats = torch::zeros({2 * c + 1}, x.options().dtype(torch::kFloat64));
    if (n_local > 0) {
      const auto [var_l, mean_l] = torch::var_mean(x, dims, /*unbiased=*/false);
      const auto m = mean_l.to(torch::kFloat64), v = var_l.to(torch::kFloat64);
      stats.narrow(0, 0, c).copy_(m * n_local);
      stats.narrow(0, c, c).copy_((v + m * m) * n_local);
      stats.narrow(0, 2 * c, 1).fill_(n_local);
    }
    group->all_reduce_sum(stats, "SyncBN statistics");
    const double n = stats[2 * c].item<double>();
    if (n < 2) {
      throw Error("SyncBN: a BatchNorm layer saw " + std::to_string(static_cast<long long>(n)) +
                  " value(s) per channel over all ranks; training needs at least 2");
    }
    const auto mean = stats.narrow(0, 0, c) / n;
    const auto var = (stats.narrow(0, c, c) / n - mean * mean).clamp_min(0.0);
    if (running_mean.defined()) {
      double f = momentum;
      if (batches.defined()) {
        batches.add_(1);
        if (momentum < 0) f = 1.0 / batches.item<double>();
      }
      running_mean.mul_(1 - f).add_(mean.to(running_mean.scalar_type()), f);
      running_var.mul_(1 - f).add_((var * (n / (n - 1))).to(running_var.scalar_type()), f);
    }
    const auto mean_f = mean.to(x.scalar_type());
    const auto invstd = torch::rsqrt(var + eps).to(x.scalar_type());
    auto scale = weight.defined() ? weight * invstd : invstd;
    auto shift = -mean_f * scale;
    if (bias.defined()) shift = shift + bias;
    ctx->save_for_backward({x, weight, mean_f, invstd});
    ctx->saved_data["group"] = group_address;
    ctx->saved_data["n"] = n;
    return x * per_channel(scale, x) + per_channel(shift, x);
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_out) {
    const auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &weight = saved[1], &mean = saved[2], &invstd = saved[3];
    auto* group = reinterpret_cast<Distributed*>(ctx->saved_data["group"].toInt());
    const double n = ctx->saved_data["n"].toDouble();
    const auto dy = grad_out[0].defined() ? grad_out[0] : torch::zeros_like(x);
    const auto dims = reduced_dims(x);
    const std::int64_t c = x.size(1);
    const auto xhat = (x - per_channel(mean, x)) * per_channel(invstd, x);
    // This rank's Σdy and Σdy·x̂ are the bias and weight gradients of its own loss; their sums
    // over the ranks give the input gradient of the loss of all ranks.
    auto sums = torch::cat({dy.sum(dims), (dy * xhat).sum(dims)});
    const auto local = sums.clone();
    group->all_reduce_sum(sums, "SyncBN gradient sums");
    const auto mean_dy = sums.narrow(0, 0, c) / n, mean_dy_xhat = sums.narrow(0, c, c) / n;
    const auto g = weight.defined() ? weight * invstd : invstd;
    const auto dx = per_channel(g, x) * (dy - per_channel(mean_dy, x) - xhat * per_channel(mean_dy_xhat, x));
    torch::Tensor dw, db;
    if (weight.defined()) {
      dw = local.narrow(0, c, c);
      db = local.narrow(0, 0, c);
    }
    return {dx, dw, db, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(),
            torch::Tensor(), torch::Tensor()};
  }
};

template <class Impl>
torch::Tensor forward_bn(Impl& bn, const torch::Tensor& x) {
  if (t_group == nullptr || !bn.is_training()) return bn.forward(x);
  const auto& o = bn.options;
  const bool running = o.track_running_stats() && bn.running_mean.defined();
  const double momentum = o.momentum() ? *o.momentum() : -1.0;
  return SyncBatchNorm::apply(x, o.affine() ? bn.weight : torch::Tensor(),
                              o.affine() ? bn.bias : torch::Tensor(),
                              running ? bn.running_mean : torch::Tensor(),
                              running ? bn.running_var : torch::Tensor(),
                              running ? bn.num_batches_tracked : torch::Tensor(), momentum, o.eps(),
                              reinterpret_cast<std::int64_t>(t_group));
}

}  // namespace

SyncBatchNormScope::SyncBatchNormScope(Distributed& group) : previous_(t_group) { t_group = &group; }
SyncBatchNormScope::~SyncBatchNormScope() { t_group = previous_; }

bool batch_norm_synced() { return t_group != nullptr; }

torch::Tensor batch_norm(torch::nn::BatchNorm1dImpl& bn, const torch::Tensor& x) { return forward_bn(bn, x); }
torch::Tensor batch_norm(torch::nn::BatchNorm2dImpl& bn, const torch::Tensor& x) { return forward_bn(bn, x); }

}  // namespace lde::nn
