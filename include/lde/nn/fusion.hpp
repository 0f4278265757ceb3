#pragma once
// Attention fusion of the agents' BEV features on the learner's grid (docs/detector.md, paper §IV-B
// "Feature Fusion and Detection"): F_fuse = FFN(Σ_i W_i ⊙ F_i).
//
// Per BEV location, multi-head attention across the agents present there: the learner (agent 0)
// is the query, every present agent (the learner included) a key/value. An agent is present at a
// location when its features cover it (projection validity) and it shared them there (the sharing
// mask S_i); the learner is always present. Pre-norm transformer block:
//   h_i = LN₁(F_i),  A = W_o · Σ_i softmax_i(q·k_i/√d) v_i   (q = W_q h_0, k_i = W_k h_i, v_i = W_v h_i)
//   Y   = F_0 + A,   F_fuse = Y + FFN(LN₂(Y))
// The output projections W_o and the FFN's last layer start at zero (`zero_init_residual`), so a
// fresh fusion is exactly the identity on the learner's features: a CP model initialised from a
// single-agent checkpoint starts as that detector and learns what the others add.
//
// Locations as the batch: attention is computed only where at least one other agent is present.
// Where the learner is alone, softmax over one key is exactly 1 and the attention output is
// W_o·W_v·h_0, which is computed directly (exact; `skip_single_locations`).

#include <cstdint>

#include <torch/torch.h>

namespace lde::nn {

struct FusionOptions {
  int heads = 8;                       // attention heads (V2X-ViT / CoBEVT use 8); must divide C
  int ffn_ratio = 2;                   // FFN hidden width = ratio·C (choice: keeps the per-cell cost low)
  bool zero_init_residual = true;      // W_o and FFN output start at 0: fusion = identity at init
  bool skip_single_locations = true;   // exact shortcut where only the learner is present
};

/// Throws ConfigError (source "fusion") for heads < 1, ffn_ratio < 1, or C not divisible by heads.
void validate(const FusionOptions& options, std::int64_t channels);

class AttentionFusionImpl : public torch::nn::Module {
 public:
  AttentionFusionImpl(std::int64_t channels, const FusionOptions& options);

  /// features: N×C×H×W float32 on the learner's grid, agent 0 = the learner (N ≥ 1).
  /// present:  N×H×W bool, agent i's features take part at (j, k); row 0 is ignored (the learner
  ///           is always present). Absent agents' features have no effect at all (even NaN).
  /// → 1×C×H×W fused features.
  torch::Tensor forward(const torch::Tensor& features, const torch::Tensor& present);

  /// Each map alone through the fusion (the learner-only path): B×C×H×W → B×C×H×W. Equals
  /// forward() of that map with no other agent present.
  torch::Tensor single(const torch::Tensor& features);

  std::int64_t channels() const { return channels_; }
  const FusionOptions& options() const { return options_; }

  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  torch::nn::Linear q_proj{nullptr}, k_proj{nullptr}, v_proj{nullptr}, out_proj{nullptr};
  torch::nn::Linear ffn1{nullptr}, ffn2{nullptr};

 private:
  /// L×C learner features + L×C attention values (before W_o) → L×C fused.
  torch::Tensor finish(const torch::Tensor& x0, const torch::Tensor& attended);

  std::int64_t channels_;
  FusionOptions options_;
};
TORCH_MODULE(AttentionFusion);

}  // namespace lde::nn
