#pragma once
// PointPillars in LibTorch (docs/detector.md), split as the collaborative model needs it:
//
//   encoder Φ_Enc  = PillarVFE ("vfe") → scatter to BEV → BaseBEVBackbone ("backbone_2d")
//                    PillarBatch  ->  F: B×C×H'×W' float32 on the output grid (pillar grid / 2)
//   decoder Φ_Dec  = AnchorHead ("dense_head": conv_cls, conv_box, conv_dir_cls)
//                    F  ->  HeadOutput (class logits, box residuals, direction logits per anchor)
//
// and, as free functions over tensors: anchors, target assignment, the residual box coder, the
// losses and post-processing (decode + rotated NMS). Parameter names follow OpenPCDet
// checkpoints: vfe.pfn_layers.0.linear.weight, backbone_2d.blocks.0.1.weight,
// backbone_2d.deblocks.0.0.weight, dense_head.conv_cls.weight, ...
//
// Anchor order everywhere: index = (j·W' + k)·A + a for output cell (row j, column k) and
// rotation a (A = anchor.rotations_rad.size()).

#include <cstdint>
#include <span>
#include <vector>

#include <torch/torch.h>

#include "lde/core/box.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/pillars.hpp"

namespace lde::nn {

// ---------------------------------------------------------------------------------------------
// Inputs

/// The pillars of B frames as tensors (one device).
struct PillarBatch {
  torch::Tensor point_features;  // N×10 float32
  torch::Tensor point_pillar;    // N int64: pillar index in [0, P) over the whole batch
  torch::Tensor pillar_coords;   // P×3 int64: (batch index, row j, column k)
  std::int64_t batch_size = 0;
  BevGrid grid;                  // the pillar grid (same for every frame of the batch)

  std::int64_t num_pillars() const { return pillar_coords.size(0); }
  PillarBatch to(const torch::Device& device) const;
};

/// Stacks per-frame pillars (all on the same grid; throws UsageError otherwise or when empty).
PillarBatch collate(std::span<const Pillars> frames);

// ---------------------------------------------------------------------------------------------
// Encoder

/// Linear(no bias) → BatchNorm1d → ReLU over the real points, then max per pillar (scatter-max).
class PFNLayerImpl : public torch::nn::Module {
 public:
  PFNLayerImpl(int in_channels, int out_channels);
  /// points: N×Cin, point_pillar: N int64 → P×Cout (pillars without points give 0).
  torch::Tensor forward(const torch::Tensor& points, const torch::Tensor& point_pillar,
                        std::int64_t num_pillars);
  torch::nn::Linear linear{nullptr};
  torch::nn::BatchNorm1d norm{nullptr};
};
TORCH_MODULE(PFNLayer);

/// OpenPCDet PillarVFE with one PFN layer ("pfn_layers.0").
class PillarVFEImpl : public torch::nn::Module {
 public:
  explicit PillarVFEImpl(const PfnOptions& options);
  /// → P×C₀ pillar features.
  torch::Tensor forward(const PillarBatch& batch);
  int out_channels() const { return out_channels_; }
  torch::nn::ModuleList pfn_layers{nullptr};

 private:
  int out_channels_;
};
TORCH_MODULE(PillarVFE);

/// OpenPCDet PointPillarScatter: pillar features P×C at pillar_coords → B×C×H×W (zeros elsewhere).
torch::Tensor scatter_to_bev(const torch::Tensor& pillar_features, const torch::Tensor& pillar_coords,
                             std::int64_t batch_size, int H, int W);

/// OpenPCDet BaseBEVBackbone: blocks (ZeroPad2d, strided conv, BN, ReLU, layer_nums × conv/BN/ReLU)
/// and deblocks (ConvTranspose2d, BN, ReLU), concatenated. B×C₀×H×W → B×C×(H/s)×(W/s).
class BaseBEVBackboneImpl : public torch::nn::Module {
 public:
  BaseBEVBackboneImpl(int in_channels, const BackboneOptions& options);
  torch::Tensor forward(const torch::Tensor& spatial_features);
  int out_channels() const { return out_channels_; }
  torch::nn::ModuleList blocks{nullptr};
  torch::nn::ModuleList deblocks{nullptr};

 private:
  int out_channels_;
};
TORCH_MODULE(BaseBEVBackbone);

/// Φ_Enc: pillars → BEV features F (B×C×H'×W'). Shares its submodules with the PointPillars
/// model it comes from (PointPillarsImpl::encoder()), or owns them when built from a config.
class PillarEncoderImpl : public torch::nn::Module {
 public:
  explicit PillarEncoderImpl(const DetectorConfig& config);
  PillarEncoderImpl(PillarVFE vfe, BaseBEVBackbone backbone_2d);
  torch::Tensor forward(const PillarBatch& batch);
  /// Pillar features scattered to B×C₀×H×W (before the backbone).
  torch::Tensor spatial_features(const PillarBatch& batch);
  int out_channels() const { return backbone_2d->out_channels(); }
  PillarVFE vfe{nullptr};
  BaseBEVBackbone backbone_2d{nullptr};
};
TORCH_MODULE(PillarEncoder);

// ---------------------------------------------------------------------------------------------
// Decoder

/// Per-anchor outputs, K = H'·W'·A anchors per frame (order: see top of file).
struct HeadOutput {
  torch::Tensor cls;  // B×K×num_classes logits (v1: num_classes = 1, vehicle)
  torch::Tensor box;  // B×K×7 residuals (see encode_boxes)
  torch::Tensor dir;  // B×K×2 direction logits
  int H = 0, W = 0, anchors_per_cell = 0;  // output grid and A
};

/// OpenPCDet AnchorHeadSingle's convolutions (1×1): conv_cls, conv_box, conv_dir_cls.
class AnchorHeadImpl : public torch::nn::Module {
 public:
  AnchorHeadImpl(int in_channels, int anchors_per_cell, int num_classes = 1);
  /// F: B×C×H'×W' → HeadOutput.
  HeadOutput forward(const torch::Tensor& features);
  torch::nn::Conv2d conv_cls{nullptr};
  torch::nn::Conv2d conv_box{nullptr};
  torch::nn::Conv2d conv_dir_cls{nullptr};

 private:
  int anchors_per_cell_;
  int num_classes_;
};
TORCH_MODULE(AnchorHead);

/// Φ_Util (paper §IV-A): max over anchors and classes of sigmoid(class logits): B×H'×W' in [0, 1].
torch::Tensor utility_map(const HeadOutput& out);

// ---------------------------------------------------------------------------------------------
// The single-agent detector

/// PointPillars = vfe + backbone_2d + dense_head (registered under those names, as OpenPCDet).
class PointPillarsImpl : public torch::nn::Module {
 public:
  explicit PointPillarsImpl(const DetectorConfig& config);
  HeadOutput forward(const PillarBatch& batch);
  /// Φ_Enc sharing this model's vfe and backbone_2d (not registered as a child: no duplicates).
  PillarEncoder encoder() const { return encoder_; }
  /// Φ_Dec.
  AnchorHead decoder() const { return dense_head; }
  const DetectorConfig& config() const { return config_; }

  PillarVFE vfe{nullptr};
  BaseBEVBackbone backbone_2d{nullptr};
  AnchorHead dense_head{nullptr};

 private:
  DetectorConfig config_;
  PillarEncoder encoder_{nullptr};
};
TORCH_MODULE(PointPillars);

// ---------------------------------------------------------------------------------------------
// Anchors, targets, box coder, losses

/// Anchors of an output grid: K×7 float32 (x, y, z, l, w, h, yaw), order (j, k, a).
struct Anchors {
  BevGrid grid;        // the output grid (pillar grid downsampled by the backbone's stride)
  torch::Tensor boxes; // K×7 float32, CPU
  int anchors_per_cell = 0;
  std::int64_t size() const { return boxes.size(0); }
};
/// `pillar` is the pillar grid; anchors sit at the centres of the output cells.
Anchors make_anchors(const BevGrid& pillar, const DetectorConfig& config);

/// Residual coder (OpenPCDet ResidualCoder): Δx, Δy / anchor BEV diagonal, Δz / anchor h,
/// log(l/lₐ), log(w/wₐ), log(h/hₐ), yaw − yawₐ. boxes, anchors: K×7 → K×7.
torch::Tensor encode_boxes(const torch::Tensor& boxes, const torch::Tensor& anchors);
torch::Tensor decode_boxes(const torch::Tensor& residuals, const torch::Tensor& anchors);

/// Targets of one frame. labels: 1 positive, 0 negative, −1 no class loss (between thresholds,
/// or matched to an ignored box).
struct AnchorTargets {
  torch::Tensor labels;       // K int64
  torch::Tensor box_targets;  // K×7 float32 residuals (zeros where labels != 1)
  torch::Tensor dir_targets;  // K int64 direction bin (0 where labels != 1)
  torch::Tensor matched_gt;   // K int64: index into `boxes` of positives, −1 otherwise
  torch::Tensor weights;      // K float32 loss weight: the matched box's weight on positives, 1 on
                              //   negatives, 0 where labels == −1
  std::int64_t num_positive = 0;
};

/// Matches anchors to `boxes` by rotated BEV IoU (lde::core): IoU ≥ pos_iou positive, < neg_iou
/// with every box negative, each box's best anchor(s) positive when force_best_anchor. Anchors
/// that would be positive for — or are not clearly negative against — an `ignored` box get
/// label −1 (unless they are positive for a regular box). `box_weights` (empty = all 1, else one
/// finite weight ≥ 0 per box) become the loss weights of each box's positive anchors. Boxes with a
/// non-finite or non-positive size are skipped with a warning.
AnchorTargets assign_targets(const Anchors& anchors, std::span<const core::Box3D> boxes,
                             std::span<const core::Box3D> ignored, const DetectorConfig& config,
                             std::span<const float> box_weights = {});

/// Direction bin of a yaw (OpenPCDet get_direction_target, 2 bins, dir_offset).
torch::Tensor direction_bins(const torch::Tensor& yaw, double dir_offset_rad);

/// B frames' targets stacked: labels B×K, box_targets B×K×7, dir_targets B×K, weights B×K.
struct BatchTargets {
  torch::Tensor labels, box_targets, dir_targets;
  torch::Tensor weights;  // B×K float32 per-anchor loss weights (undefined = 1 everywhere)
  BatchTargets to(const torch::Device& device) const;
};
BatchTargets stack_targets(std::span<const AnchorTargets> frames);

struct LossBreakdown {
  torch::Tensor total;  // scalar, differentiable
  torch::Tensor cls, box, dir;  // scalars (already weighted)
  std::int64_t num_positive = 0;
};

/// Sigmoid focal loss + smooth-L1 on residuals (yaw as sin-difference) + direction CE, each
/// normalised by the number of positives (≥ 1), weighted per anchor by targets.weights and per
/// term by LossOptions.
LossBreakdown detection_loss(const HeadOutput& out, const BatchTargets& targets,
                             const LossOptions& options);

// ---------------------------------------------------------------------------------------------
// Post-processing

struct DetectedBox {
  core::Box3D box;  // learner sensor frame
  float score = 0;
  int cls = 0;      // 0 = vehicle
};

/// Decodes frame `b` of `out` (scores, residuals, direction) and runs rotated NMS.
std::vector<DetectedBox> post_process(const HeadOutput& out, const Anchors& anchors, int b,
                                      const PostOptions& options, double dir_offset_rad);
/// Every frame of the batch.
std::vector<std::vector<DetectedBox>> post_process(const HeadOutput& out, const Anchors& anchors,
                                                   const DetectorConfig& config);

}  // namespace lde::nn
