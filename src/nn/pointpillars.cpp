// The PointPillars modules: PFN (scatter-max over real points), BEV scatter, backbone, anchor head.
#include "lde/nn/pointpillars.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "lde/core/error.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/tensor.hpp"

namespace lde::nn {

namespace F = torch::nn::functional;

PillarBatch PillarBatch::to(const torch::Device& device) const {
  PillarBatch b = *this;
  b.point_features = point_features.to(device);
  b.point_pillar = point_pillar.to(device);
  b.pillar_coords = pillar_coords.to(device);
  return b;
}

PillarBatch collate(std::span<const Pillars> frames) {
  if (frames.empty()) throw UsageError("collate: no frames");
  std::int64_t n = 0, p = 0;
  for (const auto& f : frames) {
    if (!(f.grid == frames[0].grid)) throw UsageError("collate: frames on different grids");
    n += static_cast<std::int64_t>(f.num_points());
    p += static_cast<std::int64_t>(f.num_pillars());
  }
  PillarBatch b;
  b.batch_size = static_cast<std::int64_t>(frames.size());
  b.grid = frames[0].grid;
  b.point_features = torch::empty({n, kPointFeatures}, torch::kFloat32);
  b.point_pillar = torch::empty({n}, torch::kInt64);
  b.pillar_coords = torch::empty({p, 3}, torch::kInt64);
  float* feat = b.point_features.data_ptr<float>();
  std::int64_t* pp = b.point_pillar.data_ptr<std::int64_t>();
  std::int64_t* pc = b.pillar_coords.data_ptr<std::int64_t>();
  std::int64_t pillar_base = 0;
  for (std::size_t fi = 0; fi < frames.size(); ++fi) {
    const auto& f = frames[fi];
    if (!f.point_features.empty()) {
      std::memcpy(feat, f.point_features.data(), f.point_features.size() * sizeof(float));
    }
    feat += f.point_features.size();
    for (std::int32_t q : f.point_pillar) *pp++ = pillar_base + q;
    for (std::size_t k = 0; k < f.num_pillars(); ++k) {
      *pc++ = static_cast<std::int64_t>(fi);
      *pc++ = f.pillar_cell[2 * k];
      *pc++ = f.pillar_cell[2 * k + 1];
    }
    pillar_base += static_cast<std::int64_t>(f.num_pillars());
  }
  return b;
}

// ---------------------------------------------------------------------------------------------

PFNLayerImpl::PFNLayerImpl(int in_channels, int out_channels) {
  linear = register_module(
      "linear", torch::nn::Linear(torch::nn::LinearOptions(in_channels, out_channels).bias(false)));
  norm = register_module(
      "norm", torch::nn::BatchNorm1d(
                  torch::nn::BatchNorm1dOptions(out_channels).eps(1e-3).momentum(0.01)));
}

namespace {

/// Pillar p's points are rows [offsets[p], offsets[p+1]) when point_pillar is non-decreasing in
/// [0, num_pillars) (collate's order, see Pillars); an undefined tensor otherwise.
torch::Tensor segment_offsets(const torch::Tensor& point_pillar, std::int64_t num_pillars) {
  if (point_pillar.device() != torch::kCPU || point_pillar.scalar_type() != torch::kInt64) return {};
  const auto idx = point_pillar.contiguous();
  const std::int64_t* q = idx.data_ptr<std::int64_t>();
  const std::int64_t n = idx.numel();
  auto offsets = torch::empty({num_pillars + 1}, torch::kInt64);
  std::int64_t* o = offsets.data_ptr<std::int64_t>();
  std::int64_t p = 0;  // next pillar whose start is not yet written
  for (std::int64_t i = 0; i < n; ++i) {
    if (q[i] < 0 || q[i] < p - 1 || q[i] >= num_pillars) return {};  // unsorted, out of range
    while (p <= q[i]) o[p++] = i;
  }
  while (p <= num_pillars) o[p++] = n;
  return offsets;
}

/// Max over the contiguous row segments [offsets[p], offsets[p+1]) of f(x_ik, k), for an N×C
/// float32 CPU tensor x: P×C maxima (0 for empty segments) and, for each, the first row that
/// holds it (−1 for empty segments).
template <class F>
std::pair<torch::Tensor, torch::Tensor> segment_max(const torch::Tensor& x,
                                                    const torch::Tensor& offsets, F f) {
  const std::int64_t c = x.size(1), p = offsets.size(0) - 1;
  auto out = torch::zeros({p, c}, x.options());
  auto arg = torch::full({p, c}, -1, torch::TensorOptions().dtype(torch::kInt64));
  const float* xs = x.data_ptr<float>();
  const std::int64_t* o = offsets.data_ptr<std::int64_t>();
  float* os = out.data_ptr<float>();
  std::int64_t* as = arg.data_ptr<std::int64_t>();
  at::parallel_for(0, p, 256, [&](std::int64_t b, std::int64_t e) {
    for (std::int64_t s = b; s < e; ++s) {
      if (o[s] == o[s + 1]) continue;
      float* m = os + s * c;
      std::int64_t* a = as + s * c;
      for (std::int64_t k = 0; k < c; ++k) {
        m[k] = f(xs[o[s] * c + k], k);
        a[k] = o[s];
      }
      for (std::int64_t i = o[s] + 1; i < o[s + 1]; ++i) {
        const float* r = xs + i * c;
        for (std::int64_t k = 0; k < c; ++k) {
          const float v = f(r[k], k);
          if (v > m[k]) {
            m[k] = v;
            a[k] = i;
          }
        }
      }
    }
  });
  return {out, arg};
}

/// Max over contiguous row segments of an N×C float32 CPU tensor: P×C (0 for empty segments).
/// Backward sends each output's gradient to the first row that holds the max (scatter_reduce's
/// "amax" splits it among exact ties instead; ties of positive values need duplicate points).
class SegmentMax : public torch::autograd::Function<SegmentMax> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x_in,
                               const torch::Tensor& offsets) {
    const auto x = x_in.contiguous();
    auto [out, arg] = segment_max(x, offsets, [](float v, std::int64_t) { return v; });
    ctx->save_for_backward({arg});
    ctx->saved_data["n"] = x.size(0);
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto arg = ctx->get_saved_variables()[0];
    const std::int64_t n = ctx->saved_data["n"].toInt();
    const auto g = grads[0].contiguous();
    const std::int64_t p = arg.size(0), c = arg.size(1);
    auto gx = torch::zeros({n, c}, g.options());
    const float* gs = g.data_ptr<float>();
    const std::int64_t* as = arg.data_ptr<std::int64_t>();
    float* xs = gx.data_ptr<float>();
    // Segments are disjoint row ranges: pillars in different chunks never write the same row.
    at::parallel_for(0, p, 256, [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t s = b; s < e; ++s) {
        for (std::int64_t k = 0; k < c; ++k) {
          const std::int64_t i = as[s * c + k];
          if (i >= 0) xs[i * c + k] += gs[s * c + k];
        }
      }
    });
    return {gx, torch::Tensor()};
  }
};

/// The PFN's BatchNorm, ReLU and max per pillar in one pass over the points (CPU float32, points
/// sorted by pillar): pillar (p, c) = max over p's rows i of relu(γ_c·(y_ic − μ_c)·σ_c⁻¹ + β_c),
/// with μ, σ² the batch's (train mode, biased σ² for the normalisation, the running statistics
/// updated as BatchNorm1d does) or the running ones (eval). The max's first row holds the
/// gradient, as SegmentMax; ReLU passes it where the activation is positive. Since the pillar
/// max keeps one row per (pillar, channel), the output gradient is sparse over the points, and
/// BN's backward sums run over those rows only:
///   dβ_c = Σ_i s_ic,  dγ_c = Σ_i s_ic·x̂_ic,  dy_ic = γ_c·σ_c⁻¹·(s_ic − dβ_c/N − x̂_ic·dγ_c/N)
/// (train; eval: dy = γ·σ⁻¹·s). Replaces three passes over N×C each way (BN, ReLU, max) and
/// their N×C intermediates.
class BnReluSegmentMax : public torch::autograd::Function<BnReluSegmentMax> {
 public:
  /// `batch_stats`: normalise by the batch (and, where `running_mean` is defined, update the
  /// running statistics with `factor`); else by the running statistics.
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& y_in,
                               const torch::Tensor& weight, const torch::Tensor& bias,
                               const torch::Tensor& offsets, const torch::Tensor& running_mean,
                               const torch::Tensor& running_var, bool batch_stats, double factor,
                               double eps) {
    const auto y = y_in.contiguous();
    const std::int64_t n = y.size(0), c = y.size(1);
    const float* ys = y.data_ptr<float>();
    // Per-channel mean and inverse standard deviation, in double.
    std::vector<double> mean(static_cast<std::size_t>(c)), invstd(static_cast<std::size_t>(c));
    if (batch_stats) {
      // Σ(y − y₀) and Σ(y − y₀)² in double over fixed chunks of rows (shifted by the first row
      // against cancellation), combined in chunk order: the same sums for any thread count.
      // (torch::var_mean over dim 0 of N×C took 5× longer here.)
      constexpr std::int64_t kChunk = 4096;
      const std::int64_t chunks = (n + kChunk - 1) / kChunk;
      std::vector<double> part(static_cast<std::size_t>(chunks * 2 * c), 0.0);
      at::parallel_for(0, chunks, 1, [&](std::int64_t b, std::int64_t e) {
        for (std::int64_t q = b; q < e; ++q) {
          double* s1 = part.data() + q * 2 * c;
          double* s2 = s1 + c;
          for (std::int64_t i = q * kChunk; i < std::min(n, (q + 1) * kChunk); ++i) {
            for (std::int64_t k = 0; k < c; ++k) {
              const double d = static_cast<double>(ys[i * c + k]) - ys[k];
              s1[k] += d;
              s2[k] += d * d;
            }
          }
        }
      });
      std::vector<double> s1(static_cast<std::size_t>(c), 0.0),
          s2(static_cast<std::size_t>(c), 0.0);
      for (std::int64_t q = 0; q < chunks; ++q) {
        for (std::int64_t k = 0; k < c; ++k) {
          s1[k] += part[q * 2 * c + k];
          s2[k] += part[q * 2 * c + c + k];
        }
      }
      float* rm = running_mean.defined() ? running_mean.data_ptr<float>() : nullptr;
      float* rv = running_mean.defined() ? running_var.data_ptr<float>() : nullptr;
      for (std::int64_t k = 0; k < c; ++k) {
        const double shifted_mean = s1[k] / static_cast<double>(n);
        mean[k] = ys[k] + shifted_mean;
        const double var =
            std::max(s2[k] / static_cast<double>(n) - shifted_mean * shifted_mean, 0.0);
        invstd[k] = 1.0 / std::sqrt(var + eps);
        if (rm != nullptr) {
          rm[k] = static_cast<float>((1 - factor) * rm[k] + factor * mean[k]);
          rv[k] = static_cast<float>((1 - factor) * rv[k] +
                                     factor * var * n / static_cast<double>(n - 1));
        }
      }
    } else {
      const auto rm = running_mean.accessor<float, 1>();
      const auto rv = running_var.accessor<float, 1>();
      for (std::int64_t k = 0; k < c; ++k) {
        mean[k] = rm[k];
        invstd[k] = 1.0 / std::sqrt(static_cast<double>(rv[k]) + eps);
      }
    }
    // y·scale + shift per channel, in float as the kernels that this replaces.
    std::vector<float> scale(static_cast<std::size_t>(c)), shift(static_cast<std::size_t>(c));
    const auto w = weight.defined() ? weight.contiguous() : torch::ones({c});
    const auto bb = bias.defined() ? bias.contiguous() : torch::zeros({c});
    for (std::int64_t k = 0; k < c; ++k) {
      const double g = w.data_ptr<float>()[k];
      const double b = bb.data_ptr<float>()[k];
      scale[k] = static_cast<float>(g * invstd[k]);
      shift[k] = static_cast<float>(b - mean[k] * g * invstd[k]);
    }
    auto [out, arg] = segment_max(y, offsets, [&](float v, std::int64_t k) {
      return std::max(v * scale[k] + shift[k], 0.0f);
    });
    // Where the max is 0 (every activation of the pillar ≤ 0), ReLU passes no gradient.
    arg.masked_fill_(out.le(0), -1);
    ctx->save_for_backward({y, arg, weight});
    ctx->saved_data["mean"] = torch::tensor(mean, torch::kFloat64);
    ctx->saved_data["invstd"] = torch::tensor(invstd, torch::kFloat64);
    ctx->saved_data["batch_stats"] = batch_stats;
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &y = saved[0], &arg = saved[1], &weight = saved[2];
    const auto mean_t = ctx->saved_data["mean"].toTensor(),
               invstd_t = ctx->saved_data["invstd"].toTensor();
    const bool batch_stats = ctx->saved_data["batch_stats"].toBool();
    const double* mean = mean_t.data_ptr<double>();
    const double* invstd = invstd_t.data_ptr<double>();
    const auto g = grads[0].contiguous();
    const std::int64_t n = y.size(0), c = y.size(1), p = arg.size(0);
    const float* ys = y.data_ptr<float>();
    const float* gs = g.data_ptr<float>();
    const std::int64_t* as = arg.data_ptr<std::int64_t>();
    // The sparse output gradient's sums, over the rows that hold a max.
    std::vector<double> dbeta(static_cast<std::size_t>(c), 0.0),
        dgamma(static_cast<std::size_t>(c), 0.0);
    for (std::int64_t s = 0; s < p; ++s) {
      for (std::int64_t k = 0; k < c; ++k) {
        const std::int64_t i = as[s * c + k];
        if (i < 0) continue;
        const double gv = gs[s * c + k];
        dbeta[k] += gv;
        dgamma[k] += gv * (ys[i * c + k] - mean[k]) * invstd[k];
      }
    }
    std::vector<float> gamma(static_cast<std::size_t>(c), 1.0f);
    if (weight.defined()) {
      const auto w = weight.contiguous();
      std::copy(w.data_ptr<float>(), w.data_ptr<float>() + c, gamma.begin());
    }
    // dy = a·s + b + (y − μ)·d per channel (train; eval: b = d = 0).
    std::vector<float> a(static_cast<std::size_t>(c)), b0(static_cast<std::size_t>(c)),
        d(static_cast<std::size_t>(c)), mu(static_cast<std::size_t>(c));
    for (std::int64_t k = 0; k < c; ++k) {
      const double gi = gamma[k] * invstd[k];
      a[k] = static_cast<float>(gi);
      b0[k] = batch_stats ? static_cast<float>(-gi * dbeta[k] / static_cast<double>(n)) : 0.0f;
      d[k] = batch_stats ? static_cast<float>(-gi * dgamma[k] / static_cast<double>(n) * invstd[k])
                         : 0.0f;
      mu[k] = static_cast<float>(mean[k]);
    }
    auto dy = torch::empty({n, c}, y.options());
    float* dys = dy.data_ptr<float>();
    at::parallel_for(0, n, 2048, [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t i = b; i < e; ++i) {
        for (std::int64_t k = 0; k < c; ++k)
          dys[i * c + k] = b0[k] + (ys[i * c + k] - mu[k]) * d[k];
      }
    });
    for (std::int64_t s = 0; s < p; ++s) {
      for (std::int64_t k = 0; k < c; ++k) {
        const std::int64_t i = as[s * c + k];
        if (i >= 0) dys[i * c + k] += a[k] * gs[s * c + k];
      }
    }
    torch::Tensor dw, db;
    if (weight.defined()) {
      dw = torch::tensor(dgamma, torch::kFloat64).to(torch::kFloat32);
      db = torch::tensor(dbeta, torch::kFloat64).to(torch::kFloat32);
    }
    return {dy,
            dw,
            db,
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor()};
  }
};

}  // namespace

torch::Tensor PFNLayerImpl::forward(const torch::Tensor& points, const torch::Tensor& point_pillar,
                                    std::int64_t num_pillars) {
  const std::int64_t c = linear->options.out_features();
  // No points: zeros, without BN (which needs values to normalise) — except under SyncBN, where
  // this rank's BN must still take part in the ranks' collectives (with a count of 0).
  if (points.size(0) == 0 && !(batch_norm_synced() && is_training())) {
    return torch::zeros({num_pillars, c}, points.options());
  }
  // Only the real points go through Linear/BN/ReLU (no padded slots); contiguous N×C.
  const auto y = nn::linear(*linear, points);
  // On the CPU, points come grouped by pillar: a max over contiguous segments, no scatter.
  const auto offsets = y.device() == torch::kCPU && y.scalar_type() == torch::kFloat32
                           ? segment_offsets(point_pillar, num_pillars)
                           : torch::Tensor();
  if (offsets.defined() && !batch_norm_synced()) {
    // BN, ReLU and the max in one pass, BatchNorm1d's semantics.
    const auto& o = norm->options;
    const bool batch_stats = is_training() || !o.track_running_stats();
    if (!batch_stats || y.size(0) > 1) {
      const bool running = o.track_running_stats() && norm->running_mean.defined();
      double factor = o.momentum() ? *o.momentum() : 0.0;
      if (is_training() && running && norm->num_batches_tracked.defined()) {
        norm->num_batches_tracked += 1;
        if (!o.momentum()) factor = 1.0 / norm->num_batches_tracked.item<double>();
      }
      return BnReluSegmentMax::apply(
          y, o.affine() ? norm->weight : torch::Tensor(), o.affine() ? norm->bias : torch::Tensor(),
          offsets, running ? norm->running_mean : torch::Tensor(),
          running ? norm->running_var : torch::Tensor(), batch_stats, factor, o.eps());
    }
  }
  auto x = torch::relu(batch_norm(*norm, y));
  if (offsets.defined()) return SegmentMax::apply(x, offsets);
  auto out = torch::zeros({num_pillars, c}, points.options());
  auto index = point_pillar.unsqueeze(1).expand({x.size(0), c});
  // ReLU output >= 0 and every pillar has a point, so include_self=false over zeros is exact.
  return out.scatter_reduce(0, index, x, "amax", /*include_self=*/false);
}

PillarVFEImpl::PillarVFEImpl(const PfnOptions& options) : out_channels_(options.out_channels) {
  pfn_layers = register_module("pfn_layers", torch::nn::ModuleList());
  pfn_layers->push_back(PFNLayer(kPointFeatures, options.out_channels));
}

torch::Tensor PillarVFEImpl::forward(const PillarBatch& batch) {
  return pfn_layers->at<PFNLayerImpl>(0).forward(batch.point_features, batch.point_pillar,
                                                 batch.num_pillars());
}

torch::Tensor scatter_to_bev(const torch::Tensor& pillar_features, const torch::Tensor& pillar_coords,
                             std::int64_t batch_size, int H, int W) {
  TORCH_CHECK(pillar_features.dim() == 2, "scatter_to_bev: pillar features must be P×C");
  TORCH_CHECK(pillar_coords.dim() == 2 && pillar_coords.size(1) == 3 &&
                  pillar_coords.size(0) == pillar_features.size(0),
              "scatter_to_bev: pillar coords must be P×3 (b, j, k)");
  const std::int64_t c = pillar_features.size(1);
  const std::int64_t hw = static_cast<std::int64_t>(H) * W;
  auto idx = pillar_coords.select(1, 0) * hw + pillar_coords.select(1, 1) * W +
             pillar_coords.select(1, 2);
  auto canvas = torch::zeros({batch_size * hw, c}, pillar_features.options());
  canvas = canvas.index_copy(0, idx, pillar_features);
  // B×H×W×C memory seen as B×C×H×W: channels-last, the layout the backbone runs in (no copy).
  return canvas.view({batch_size, H, W, c}).permute({0, 3, 1, 2});
}

// ---------------------------------------------------------------------------------------------

namespace {

torch::nn::BatchNorm2d bn2d(int c) {
  return torch::nn::BatchNorm2d(torch::nn::BatchNorm2dOptions(c).eps(1e-3).momentum(0.01));
}

}  // namespace

BaseBEVBackboneImpl::BaseBEVBackboneImpl(int in_channels, const BackboneOptions& o) {
  blocks = register_module("blocks", torch::nn::ModuleList());
  deblocks = register_module("deblocks", torch::nn::ModuleList());
  int c_in = in_channels;
  out_channels_ = 0;
  for (std::size_t i = 0; i < o.layer_nums.size(); ++i) {
    const int c = o.num_filters[i];
    torch::nn::Sequential block;
    block->push_back(torch::nn::ZeroPad2d(torch::nn::ZeroPad2dOptions(1)));
    block->push_back(torch::nn::Conv2d(
        torch::nn::Conv2dOptions(c_in, c, 3).stride(o.layer_strides[i]).padding(0).bias(false)));
    block->push_back(bn2d(c));
    block->push_back(torch::nn::ReLU());
    for (int k = 0; k < o.layer_nums[i]; ++k) {
      block->push_back(
          torch::nn::Conv2d(torch::nn::Conv2dOptions(c, c, 3).padding(1).bias(false)));
      block->push_back(bn2d(c));
      block->push_back(torch::nn::ReLU());
    }
    blocks->push_back(block);
    const int up = o.num_upsample_filters[i];
    const int s = o.upsample_strides[i];
    torch::nn::Sequential deblock;
    deblock->push_back(torch::nn::ConvTranspose2d(
        torch::nn::ConvTranspose2dOptions(c, up, s).stride(s).bias(false)));
    deblock->push_back(bn2d(up));
    deblock->push_back(torch::nn::ReLU());
    deblocks->push_back(deblock);
    out_channels_ += up;
    c_in = c;
  }
}

namespace {

/// One layer of a block or deblock that has no faster form here (BN, ReLU, or a Conv(Transpose)2d
/// of another kind).
torch::Tensor run_layer(torch::nn::Module& m, torch::Tensor x) {
  if (auto* bn = m.as<torch::nn::BatchNorm2dImpl>()) return batch_norm(*bn, x);
  if (auto* relu = m.as<torch::nn::ReLUImpl>()) {
    // Without autograd, in place: x is always the previous layer's fresh output (a block starts
    // with a convolution), and a new buffer costs a pass over memory that is not yet mapped.
    if (!torch::GradMode::is_enabled()) return x.relu_();
    return relu->forward(x);
  }
  if (auto* conv = m.as<torch::nn::Conv2dImpl>()) return conv->forward(x);
  if (auto* deconv = m.as<torch::nn::ConvTranspose2dImpl>()) return deconv->forward(x);
  if (auto* zp = m.as<torch::nn::ZeroPad2dImpl>()) return zp->forward(x);
  throw Error("BaseBEVBackbone: unexpected layer " + m.name());
}

/// Eval-mode BatchNorm2d as y = x·scale + shift per channel; undefined when `m` is not an eval BN
/// with running statistics.
struct BnAffine {
  torch::Tensor scale, shift;
};
BnAffine eval_bn(const torch::nn::Module& m) {
  const auto* bn = m.as<torch::nn::BatchNorm2dImpl>();
  if (bn == nullptr || bn->is_training() || !bn->running_mean.defined() || !bn->weight.defined()) {
    return {};
  }
  const auto scale = bn->weight * torch::rsqrt(bn->running_var + bn->options.eps());
  return {scale, bn->bias - bn->running_mean * scale};
}

/// Whether BN is folded into the convolution before it: eval mode inside c10::InferenceMode
/// (Detector, CpDetector), so that the folded weights need no autograd and training is untouched.
bool fold_batchnorm(const torch::nn::SequentialImpl& s) {
  return !s.is_training() && c10::InferenceMode::is_enabled();
}

/// A block (ZeroPad2d, Conv2d, BN, ReLU, ...) with each ZeroPad2d folded into the next
/// convolution's padding, so that the activations stay channels-last (constant padding would
/// copy them back to NCHW). Same values as the Sequential's own forward.
torch::Tensor run_block(torch::nn::SequentialImpl& block, torch::Tensor x) {
  std::int64_t pad = 0;  // a ZeroPad2d's padding, waiting for the next convolution
  for (std::size_t k = 0; k < block.size(); ++k) {
    const auto& m = block.ptr(k);
    if (const auto* zp = m->as<torch::nn::ZeroPad2dImpl>()) {
      const auto& v = zp->options.padding();
      if (v->at(0) != v->at(1) || v->at(1) != v->at(2) || v->at(2) != v->at(3)) {
        throw Error("BaseBEVBackbone: uneven ZeroPad2d");
      }
      pad += v->at(0);
      continue;
    }
    if (auto* conv = m->as<torch::nn::Conv2dImpl>()) {
      const auto& o = conv->options;
      const auto* p = c10::get_if<torch::ExpandingArray<2>>(&o.padding());
      if (p != nullptr && c10::get_if<torch::enumtype::kZeros>(&o.padding_mode()) != nullptr) {
        const std::vector<std::int64_t> padding{(*p)->at(0) + pad, (*p)->at(1) + pad};
        torch::Tensor w = conv->weight, b = conv->bias;
        // Inference: BN folded into this convolution (one pass over the activations less).
        if (k + 1 < block.size() && fold_batchnorm(block)) {
          if (const auto bn = eval_bn(*block.ptr(k + 1)); bn.scale.defined()) {
            w = w * bn.scale.view({-1, 1, 1, 1});
            b = b.defined() ? b * bn.scale + bn.shift : bn.shift;
            ++k;
          }
        }
        x = torch::conv2d(x, w, b, *o.stride(), padding, *o.dilation(), o.groups());
        pad = 0;
        continue;
      }
    }
    if (pad != 0) throw Error("BaseBEVBackbone: ZeroPad2d not followed by a zero-padded Conv2d");
    x = run_layer(*m, x);
  }
  if (pad != 0) throw Error("BaseBEVBackbone: ZeroPad2d at the end of a block");
  return x;
}

/// ConvTranspose2d with kernel == stride s (no padding, groups, dilation): every input pixel
/// writes its own s×s output patch, so it is a 1×1 convolution to s²·C_out channels followed by
/// a pixel shuffle — the same sums, on the fast (oneDNN, channels-last) convolution path instead
/// of LibTorch's native transposed convolution. Undefined when the deconvolution is not of that
/// kind.
torch::Tensor deconv_as_conv(const torch::nn::ConvTranspose2dImpl& d, const torch::Tensor& x,
                             const BnAffine& bn) {
  const auto& o = d.options;
  const auto* pad = c10::get_if<torch::ExpandingArray<2>>(&o.padding());
  if (pad == nullptr) return {};
  const auto k = *o.kernel_size(), s = *o.stride(), p = **pad, op = *o.output_padding();
  const auto dil = *o.dilation();
  if (k[0] != s[0] || k[1] != s[1] || s[0] != s[1] || p[0] != 0 || p[1] != 0 || op[0] != 0 ||
      op[1] != 0 || dil[0] != 1 || dil[1] != 1 || o.groups() != 1 || d.bias.defined() ||
      x.dim() != 4) {
    return {};
  }
  const std::int64_t st = s[0];
  const std::int64_t c_in = d.weight.size(0), c_out = d.weight.size(1);
  // weight c_in×c_out×s×s → (i·s + j)·c_out + c_out' rows: the shuffle below then moves whole
  // c_out-channel vectors.
  auto w = d.weight.permute({2, 3, 1, 0}).reshape({st * st * c_out, c_in, 1, 1});
  torch::Tensor b;
  if (bn.scale.defined()) {  // BN folded in: every output row c_out' scales by its channel's
    w = w * bn.scale.repeat({st * st}).view({-1, 1, 1, 1});
    b = bn.shift.repeat({st * st});
  }
  auto y = torch::conv2d(x, w, b);
  if (st == 1) return y;
  const auto B = y.size(0), H = y.size(2), W = y.size(3);
  // y as B×H×W×s×s×c_out (channels-last memory) → B×H×s×W×s×c_out → B×c_out×sH×sW channels-last.
  y = y.contiguous(torch::MemoryFormat::ChannelsLast)
          .permute({0, 2, 3, 1})
          .view({B, H, W, st, st, c_out})
          .permute({0, 1, 3, 2, 4, 5})
          .contiguous()
          .view({B, H * st, W * st, c_out})
          .permute({0, 3, 1, 2});
  return y;
}

torch::Tensor run_deblock(torch::nn::SequentialImpl& deblock, torch::Tensor x) {
  for (std::size_t k = 0; k < deblock.size(); ++k) {
    if (const auto* d = deblock.ptr(k)->as<torch::nn::ConvTranspose2dImpl>()) {
      BnAffine bn;
      if (k + 1 < deblock.size() && fold_batchnorm(deblock)) bn = eval_bn(*deblock.ptr(k + 1));
      if (auto y = deconv_as_conv(*d, x, bn); y.defined()) {
        x = y;
        if (bn.scale.defined()) ++k;
        continue;
      }
    }
    x = run_layer(*deblock.ptr(k), x);
  }
  return x;
}

}  // namespace

torch::Tensor BaseBEVBackboneImpl::forward(const torch::Tensor& spatial_features) {
  std::vector<torch::Tensor> ups;
  // Channels-last (NHWC) throughout: oneDNN's convolutions are fastest on it, and the BEV scatter
  // writes it directly.
  auto x = spatial_features.contiguous(torch::MemoryFormat::ChannelsLast);
  for (std::size_t i = 0; i < blocks->size(); ++i) {
    x = run_block(blocks->at<torch::nn::SequentialImpl>(i), x);
    ups.push_back(run_deblock(deblocks->at<torch::nn::SequentialImpl>(i), x));
  }
  return ups.size() == 1 ? ups[0] : torch::cat(ups, 1);
}

PillarEncoderImpl::PillarEncoderImpl(const DetectorConfig& config)
    : PillarEncoderImpl(PillarVFE(config.pfn),
                        BaseBEVBackbone(config.pfn.out_channels, config.backbone)) {}

PillarEncoderImpl::PillarEncoderImpl(PillarVFE vfe_module, BaseBEVBackbone backbone) {
  vfe = register_module("vfe", std::move(vfe_module));
  backbone_2d = register_module("backbone_2d", std::move(backbone));
}

torch::Tensor PillarEncoderImpl::spatial_features(const PillarBatch& batch) {
  auto pillar_features = vfe->forward(batch);
  return scatter_to_bev(pillar_features, batch.pillar_coords, batch.batch_size, batch.grid.H,
                        batch.grid.W);
}

torch::Tensor PillarEncoderImpl::forward(const PillarBatch& batch) {
  return backbone_2d->forward(spatial_features(batch));
}

// ---------------------------------------------------------------------------------------------

AnchorHeadImpl::AnchorHeadImpl(int in_channels, int anchors_per_cell, int num_classes)
    : anchors_per_cell_(anchors_per_cell), num_classes_(num_classes) {
  conv_cls = register_module(
      "conv_cls",
      torch::nn::Conv2d(torch::nn::Conv2dOptions(in_channels, anchors_per_cell * num_classes, 1)));
  conv_box = register_module(
      "conv_box", torch::nn::Conv2d(torch::nn::Conv2dOptions(in_channels, anchors_per_cell * 7, 1)));
  conv_dir_cls = register_module(
      "conv_dir_cls",
      torch::nn::Conv2d(torch::nn::Conv2dOptions(in_channels, anchors_per_cell * 2, 1)));
  // OpenPCDet AnchorHeadSingle.init_weights: prior π = 0.01 on the class logits, small box init.
  torch::NoGradGuard no_grad;
  const double pi = 0.01;
  conv_cls->bias.fill_(-std::log((1 - pi) / pi));
  torch::nn::init::normal_(conv_box->weight, 0.0, 0.001);
}

HeadOutput AnchorHeadImpl::forward(const torch::Tensor& features) {
  TORCH_CHECK(features.dim() == 4, "AnchorHead: features must be B×C×H×W");
  const auto B = features.size(0), H = features.size(2), W = features.size(3);
  HeadOutput out;
  out.H = static_cast<int>(H);
  out.W = static_cast<int>(W);
  out.anchors_per_cell = anchors_per_cell_;
  const std::int64_t K = H * W * anchors_per_cell_;
  out.cls = conv_cls(features).permute({0, 2, 3, 1}).reshape({B, K, num_classes_});
  out.box = conv_box(features).permute({0, 2, 3, 1}).reshape({B, K, 7});
  out.dir = conv_dir_cls(features).permute({0, 2, 3, 1}).reshape({B, K, 2});
  return out;
}

torch::Tensor utility_map(const HeadOutput& out) {
  const auto B = out.cls.size(0);
  return torch::sigmoid(out.cls).reshape({B, out.H, out.W, -1}).amax(-1);
}

// ---------------------------------------------------------------------------------------------

PointPillarsImpl::PointPillarsImpl(const DetectorConfig& config) : config_(config) {
  validate(config_, "model config");
  vfe = register_module("vfe", PillarVFE(config.pfn));
  backbone_2d = register_module("backbone_2d",
                                BaseBEVBackbone(config.pfn.out_channels, config.backbone));
  dense_head = register_module(
      "dense_head", AnchorHead(backbone_2d->out_channels(),
                               static_cast<int>(config.anchor.rotations_rad.size())));
  encoder_ = PillarEncoder(vfe, backbone_2d);
}

HeadOutput PointPillarsImpl::forward(const PillarBatch& batch) {
  return dense_head->forward(encoder_->forward(batch));
}

}  // namespace lde::nn
