#include "lde/nn/fusion.hpp"

#include <cmath>
#include <limits>

#include "lde/core/error.hpp"
#include "lde/nn/tensor.hpp"

namespace lde::nn {

void validate(const FusionOptions& options, std::int64_t channels) {
  if (options.heads < 1) throw ConfigError("fusion", "heads", "must be >= 1");
  if (options.ffn_ratio < 1) throw ConfigError("fusion", "ffn_ratio", "must be >= 1");
  if (channels < 1) throw ConfigError("fusion", "channels", "must be >= 1");
  if (channels % options.heads != 0) {
    throw ConfigError("fusion", "heads",
                      std::to_string(options.heads) + " heads do not divide " +
                          std::to_string(channels) + " channels");
  }
}

AttentionFusionImpl::AttentionFusionImpl(std::int64_t channels, const FusionOptions& options)
    : channels_(channels), options_(options) {
  validate(options, channels);
  const auto C = channels;
  norm1 = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
  norm2 = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
  q_proj = register_module("q_proj", torch::nn::Linear(C, C));
  k_proj = register_module("k_proj", torch::nn::Linear(C, C));
  v_proj = register_module("v_proj", torch::nn::Linear(C, C));
  out_proj = register_module("out_proj", torch::nn::Linear(C, C));
  ffn1 = register_module("ffn1", torch::nn::Linear(C, C * options.ffn_ratio));
  ffn2 = register_module("ffn2", torch::nn::Linear(C * options.ffn_ratio, C));
  if (options.zero_init_residual) {
    torch::NoGradGuard no_grad;
    out_proj->weight.zero_();
    out_proj->bias.zero_();
    ffn2->weight.zero_();
    ffn2->bias.zero_();
  }
}

torch::Tensor AttentionFusionImpl::finish(const torch::Tensor& x0, const torch::Tensor& attended) {
  auto y = x0 + linear(*out_proj, attended);
  auto hidden = linear(*ffn1, norm2(y));
  hidden = torch::GradMode::is_enabled() ? torch::relu(hidden) : hidden.relu_();  // fresh: in place
  return y + linear(*ffn2, hidden);
}

torch::Tensor AttentionFusionImpl::forward(const torch::Tensor& features,
                                           const torch::Tensor& present) {
  TORCH_CHECK(features.dim() == 4, "fusion: features must be N×C×H×W, got ", features.sizes());
  TORCH_CHECK(features.size(0) >= 1, "fusion: needs at least the learner's features");
  TORCH_CHECK(features.size(1) == channels_, "fusion: ", features.size(1),
              " channels, built for ", channels_);
  TORCH_CHECK(present.dim() == 3 && present.size(0) == features.size(0) &&
                  present.size(1) == features.size(2) && present.size(2) == features.size(3),
              "fusion: present must be N×H×W = ", features.size(0), "×", features.size(2), "×",
              features.size(3), ", got ", present.sizes());
  TORCH_CHECK(present.scalar_type() == torch::kBool, "fusion: present must be bool");
  const auto N = features.size(0), C = channels_, H = features.size(2), W = features.size(3);
  const auto L = H * W;
  const std::int64_t heads = options_.heads, d = C / heads;

  // L×N×C with C innermost (a view of channels-last maps, which the gathers below read by rows;
  // maps in another layout, e.g. decoded from the sharing packets, are converted once).
  const auto x =
      features.contiguous(torch::MemoryFormat::ChannelsLast).reshape({N, C, L}).permute({2, 0, 1});
  const auto x0 = x.select(1, 0);                                   // L×C
  // The learner-alone path everywhere: softmax over the single key is 1.
  auto attended = linear(*v_proj, norm1(x0));  // L×C

  auto pres = present.to(features.device()).reshape({N, L}).t();  // L×N
  if (N > 1) {
    torch::Tensor idx;
    if (options_.skip_single_locations) {
      idx = pres.slice(1, 1).any(1).nonzero().squeeze(1);  // locations where another agent is
    } else {
      idx = torch::arange(L, torch::TensorOptions().dtype(torch::kLong).device(features.device()));
    }
    const auto M = idx.size(0);
    if (M > 0) {
      auto mask = pres.index_select(0, idx).clone();  // M×N
      mask.select(1, 0).fill_(true);                  // the learner is always present
      // Zero absent agents before anything touches them, so that not even NaN/Inf leaks.
      const auto xm = torch::where(mask.unsqueeze(2), x.index_select(0, idx),
                                   torch::zeros({}, features.options()));  // M×N×C
      const auto hm = norm1(xm);
      const auto q = linear(*q_proj, hm.select(1, 0)).view({M, 1, heads, d});
      const auto k = linear(*k_proj, hm).view({M, N, heads, d});
      const auto v = linear(*v_proj, hm).view({M, N, heads, d});
      auto logits = (q * k).sum(3) / std::sqrt(static_cast<double>(d));  // M×N×heads
      logits = logits.masked_fill(mask.logical_not().unsqueeze(2),
                                  -std::numeric_limits<float>::infinity());
      const auto w = torch::softmax(logits, /*dim=*/1);  // attention weights W_i per head
      const auto out = (w.unsqueeze(3) * v).sum(1).reshape({M, C});  // Σ_i W_i ⊙ v_i
      attended = attended.index_put({idx}, out);
    }
  }
  const auto fused = finish(x0, attended);  // L×C
  return fused.t().reshape({1, C, H, W});
}

torch::Tensor AttentionFusionImpl::single(const torch::Tensor& features) {
  TORCH_CHECK(features.dim() == 4 && features.size(1) == channels_,
              "fusion.single: features must be B×", channels_, "×H×W, got ", features.sizes());
  const auto B = features.size(0), C = channels_, H = features.size(2), W = features.size(3);
  const auto x = features.contiguous(torch::MemoryFormat::ChannelsLast)
                     .reshape({B, C, H * W})
                     .transpose(1, 2);  // B×L×C, rows contiguous
  const auto fused = finish(x, linear(*v_proj, norm1(x)));
  return fused.transpose(1, 2).reshape({B, C, H, W});
}

}  // namespace lde::nn
