// Anchors, target assignment, the residual box coder, losses and post-processing
// (docs/detector.md).
#include <algorithm>
#include <cmath>
#include <numbers>

#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"
#include "lde/core/log.hpp"
#include "lde/nn/pointpillars.hpp"

namespace lde::nn {

Anchors make_anchors(const BevGrid& pillar, const DetectorConfig& config) {
  Anchors a;
  a.grid = pillar.downsampled(config.backbone.output_stride());
  const auto& o = config.anchor;
  a.anchors_per_cell = static_cast<int>(o.rotations_rad.size());
  const std::int64_t K = static_cast<std::int64_t>(a.grid.H) * a.grid.W * a.anchors_per_cell;
  a.boxes = torch::empty({K, 7}, torch::kFloat32);
  float* p = a.boxes.data_ptr<float>();
  for (int j = 0; j < a.grid.H; ++j) {
    for (int k = 0; k < a.grid.W; ++k) {
      for (double yaw : o.rotations_rad) {
        *p++ = static_cast<float>(a.grid.cell_center_x(k));
        *p++ = static_cast<float>(a.grid.cell_center_y(j));
        *p++ = static_cast<float>(o.z_center_m);
        *p++ = static_cast<float>(o.length_m);
        *p++ = static_cast<float>(o.width_m);
        *p++ = static_cast<float>(o.height_m);
        *p++ = static_cast<float>(yaw);
      }
    }
  }
  return a;
}

torch::Tensor encode_boxes(const torch::Tensor& boxes, const torch::Tensor& anchors) {
  TORCH_CHECK(boxes.size(-1) == 7 && anchors.size(-1) == 7, "encode_boxes: boxes must be K×7");
  auto g = boxes.unbind(-1);
  auto a = anchors.unbind(-1);
  auto diag = torch::sqrt(a[3] * a[3] + a[4] * a[4]);
  return torch::stack({(g[0] - a[0]) / diag, (g[1] - a[1]) / diag, (g[2] - a[2]) / a[5],
                       torch::log(g[3] / a[3]), torch::log(g[4] / a[4]), torch::log(g[5] / a[5]),
                       g[6] - a[6]},
                      -1);
}

torch::Tensor decode_boxes(const torch::Tensor& r, const torch::Tensor& anchors) {
  TORCH_CHECK(r.size(-1) == 7 && anchors.size(-1) == 7, "decode_boxes: residuals must be K×7");
  auto t = r.unbind(-1);
  auto a = anchors.unbind(-1);
  auto diag = torch::sqrt(a[3] * a[3] + a[4] * a[4]);
  return torch::stack({t[0] * diag + a[0], t[1] * diag + a[1], t[2] * a[5] + a[2],
                       torch::exp(t[3]) * a[3], torch::exp(t[4]) * a[4], torch::exp(t[5]) * a[5],
                       t[6] + a[6]},
                      -1);
}

torch::Tensor direction_bins(const torch::Tensor& yaw, double dir_offset_rad) {
  const double two_pi = 2 * std::numbers::pi;
  auto rot = yaw - dir_offset_rad;
  auto offset_rot = rot - torch::floor(rot / two_pi) * two_pi;  // [0, 2π)
  return torch::floor(offset_rot / std::numbers::pi).clamp(0, 1).to(torch::kInt64);
}

namespace {

// Sizes under a millimetre are no object (DAIR's reader drops them too); a positive denormal
// (5e-324 m) becomes 0 in float and its size target log(0) = -inf diverged fine-tuning at step 1.
constexpr double kMinSizeM = 1e-3;

bool usable(const core::Box3D& b) {
  return std::isfinite(b.x) && std::isfinite(b.y) && std::isfinite(b.z) && std::isfinite(b.yaw) &&
         std::isfinite(b.l) && std::isfinite(b.w) && std::isfinite(b.h) && b.l >= kMinSizeM && b.w >= kMinSizeM &&
         b.h >= kMinSizeM;
}

// Per anchor: best IoU and which box; per box: its best IoU and the anchors reaching it.
struct Overlaps {
  std::vector<float> best_iou;      // K
  std::vector<std::int32_t> best;   // K, -1 none
  std::vector<std::vector<std::int64_t>> forced;  // per box
  std::vector<float> forced_iou;    // per box
};

Overlaps overlaps(const Anchors& anchors, const std::vector<core::Box3D>& anchor_boxes,
                  std::span<const core::Box3D> boxes) {
  const std::int64_t K = anchors.size();
  const auto& g = anchors.grid;
  const int A = anchors.anchors_per_cell;
  Overlaps o;
  o.best_iou.assign(K, 0.f);
  o.best.assign(K, -1);
  o.forced.resize(boxes.size());
  o.forced_iou.assign(boxes.size(), 0.f);
  double anchor_radius = 0;
  for (std::size_t a = 0; a < static_cast<std::size_t>(std::min<std::int64_t>(K, A)); ++a) {
    anchor_radius = std::max(anchor_radius, 0.5 * std::hypot(anchor_boxes[a].l, anchor_boxes[a].w));
  }
  std::vector<core::Box3D> cand;
  std::vector<std::int64_t> cand_idx;
  for (std::size_t m = 0; m < boxes.size(); ++m) {
    const auto& b = boxes[m];
    // Only anchors whose circumscribed circle can touch the box's (exact IoU on those).
    const double r = 0.5 * std::hypot(b.l, b.w) + anchor_radius;
    const int k0 = std::max(0, static_cast<int>(std::floor((b.x - r - g.range.x_min) / g.res_m)));
    const int k1 = std::min(g.W - 1, static_cast<int>(std::floor((b.x + r - g.range.x_min) / g.res_m)));
    const int j0 = std::max(0, static_cast<int>(std::floor((b.y - r - g.range.y_min) / g.res_m)));
    const int j1 = std::min(g.H - 1, static_cast<int>(std::floor((b.y + r - g.range.y_min) / g.res_m)));
    cand.clear();
    cand_idx.clear();
    for (int j = j0; j <= j1; ++j) {
      for (int k = k0; k <= k1; ++k) {
        for (int a = 0; a < A; ++a) {
          const std::int64_t idx = (static_cast<std::int64_t>(j) * g.W + k) * A + a;
          cand.push_back(anchor_boxes[idx]);
          cand_idx.push_back(idx);
        }
      }
    }
    if (cand.empty()) continue;
    const std::vector<double> iou = core::bev_iou_matrix(cand, std::span<const core::Box3D>(&b, 1));
    float box_best = 0.f;
    for (std::size_t c = 0; c < cand.size(); ++c) box_best = std::max(box_best, static_cast<float>(iou[c]));
    o.forced_iou[m] = box_best;
    for (std::size_t c = 0; c < cand.size(); ++c) {
      const float v = static_cast<float>(iou[c]);
      const std::int64_t idx = cand_idx[c];
      if (v > o.best_iou[idx]) {
        o.best_iou[idx] = v;
        o.best[idx] = static_cast<std::int32_t>(m);
      }
      if (box_best > 0.f && v == box_best) o.forced[m].push_back(idx);
    }
  }
  return o;
}

/// The boxes the assigner can use and, for each, its index in the caller's span.
struct UsableBoxes {
  std::vector<core::Box3D> boxes;
  std::vector<std::int64_t> index;
};

UsableBoxes usable_boxes(std::span<const core::Box3D> in, const char* what) {
  UsableBoxes out;
  out.boxes.reserve(in.size());
  out.index.reserve(in.size());
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (usable(in[i])) {
      out.boxes.push_back(in[i]);
      out.index.push_back(static_cast<std::int64_t>(i));
    } else {
      log().warn("assign_targets: skipping a {} box with a non-finite pose or a size under 1 mm", what);
    }
  }
  return out;
}

}  // namespace

AnchorTargets assign_targets(const Anchors& anchors, std::span<const core::Box3D> boxes_in,
                             std::span<const core::Box3D> ignored_in, const DetectorConfig& config,
                             std::span<const float> box_weights) {
  const std::int64_t K = anchors.size();
  const auto& t = config.target;
  if (!box_weights.empty() && box_weights.size() != boxes_in.size()) {
    throw UsageError("assign_targets: " + std::to_string(box_weights.size()) + " weights for " +
                     std::to_string(boxes_in.size()) + " boxes");
  }
  for (float w : box_weights) {
    if (!std::isfinite(w) || w < 0) throw UsageError("assign_targets: a box weight is negative or not finite");
  }
  const UsableBoxes usable_targets = usable_boxes(boxes_in, "target");
  const std::vector<core::Box3D>& boxes = usable_targets.boxes;
  const std::vector<core::Box3D> ignored = usable_boxes(ignored_in, "ignored").boxes;

  std::vector<core::Box3D> anchor_boxes(K);
  {
    auto acc = anchors.boxes.accessor<float, 2>();
    for (std::int64_t i = 0; i < K; ++i) {
      anchor_boxes[i] = {acc[i][0], acc[i][1], acc[i][2], acc[i][3], acc[i][4], acc[i][5], acc[i][6]};
    }
  }
  const Overlaps reg = overlaps(anchors, anchor_boxes, boxes);

  std::vector<std::int64_t> labels(K, -1);
  std::vector<std::int64_t> matched(K, -1);
  for (std::int64_t i = 0; i < K; ++i) {
    if (reg.best_iou[i] >= t.pos_iou) {
      labels[i] = 1;
      matched[i] = reg.best[i];
    } else if (reg.best_iou[i] < t.neg_iou) {
      labels[i] = 0;
    }
  }
  if (t.force_best_anchor) {
    for (std::size_t m = 0; m < boxes.size(); ++m) {
      for (std::int64_t i : reg.forced[m]) {
        // An anchor that is the best of two boxes goes to the one it overlaps more.
        if (labels[i] == 1 && matched[i] >= 0 && matched[i] != static_cast<std::int64_t>(m) &&
            reg.best[i] != static_cast<std::int32_t>(m)) {
          continue;
        }
        labels[i] = 1;
        matched[i] = static_cast<std::int64_t>(m);
      }
    }
  }
  if (!ignored.empty()) {
    const Overlaps ign = overlaps(anchors, anchor_boxes, ignored);
    for (std::int64_t i = 0; i < K; ++i) {
      if (labels[i] != 1 && ign.best_iou[i] >= t.neg_iou) labels[i] = -1;
    }
    for (const auto& f : ign.forced) {
      for (std::int64_t i : f) {
        if (labels[i] != 1) labels[i] = -1;
      }
    }
  }

  // Loss weights: the matched box's weight on positives, 1 on negatives, 0 where no class loss.
  std::vector<float> weights(K);
  for (std::int64_t i = 0; i < K; ++i) {
    if (labels[i] == 1) {
      weights[i] = box_weights.empty() ? 1.0f : box_weights[usable_targets.index[matched[i]]];
    } else {
      weights[i] = labels[i] == 0 ? 1.0f : 0.0f;
    }
  }

  AnchorTargets out;
  out.labels = torch::from_blob(labels.data(), {K}, torch::kInt64).clone();
  out.weights = torch::from_blob(weights.data(), {K}, torch::kFloat32).clone();
  out.box_targets = torch::zeros({K, 7}, torch::kFloat32);
  out.dir_targets = torch::zeros({K}, torch::kInt64);
  auto pos = (out.labels == 1).nonzero().squeeze(1);
  out.num_positive = pos.size(0);
  if (out.num_positive > 0) {
    std::vector<float> gt(boxes.size() * 7);
    for (std::size_t m = 0; m < boxes.size(); ++m) {
      const auto& b = boxes[m];
      const float v[7] = {float(b.x), float(b.y), float(b.z), float(b.l), float(b.w), float(b.h),
                          float(b.yaw)};
      std::copy(v, v + 7, gt.begin() + 7 * m);
    }
    auto gt_t = torch::from_blob(gt.data(), {static_cast<std::int64_t>(boxes.size()), 7},
                                 torch::kFloat32);
    auto matched_usable = torch::from_blob(matched.data(), {K}, torch::kInt64);
    auto matched_boxes = gt_t.index_select(0, matched_usable.index_select(0, pos));
    out.box_targets.index_put_({pos}, encode_boxes(matched_boxes, anchors.boxes.index_select(0, pos)));
    out.dir_targets.index_put_(
        {pos}, direction_bins(matched_boxes.select(1, 6), config.loss.dir_offset_rad));
  }
  // matched_gt indexes the caller's `boxes`, not the usable subset the IoUs were computed on.
  for (std::int64_t i = 0; i < K; ++i) {
    if (matched[i] >= 0) matched[i] = usable_targets.index[matched[i]];
  }
  out.matched_gt = torch::from_blob(matched.data(), {K}, torch::kInt64).clone();
  return out;
}

BatchTargets BatchTargets::to(const torch::Device& device) const {
  return {labels.to(device), box_targets.to(device), dir_targets.to(device), weights.to(device)};
}

BatchTargets stack_targets(std::span<const AnchorTargets> frames) {
  if (frames.empty()) throw UsageError("stack_targets: no frames");
  std::vector<torch::Tensor> l, b, d, w;
  for (const auto& f : frames) {
    l.push_back(f.labels);
    b.push_back(f.box_targets);
    d.push_back(f.dir_targets);
    w.push_back(f.weights.defined() ? f.weights : (f.labels >= 0).to(torch::kFloat32));
  }
  return {torch::stack(l), torch::stack(b), torch::stack(d), torch::stack(w)};
}

LossBreakdown detection_loss(const HeadOutput& out, const BatchTargets& targets,
                             const LossOptions& o) {
  const auto& labels = targets.labels;  // B×K
  TORCH_CHECK(labels.sizes() == out.cls.sizes().slice(0, 2),
              "detection_loss: targets do not match the head output (anchors/grid differ)");
  const double B = static_cast<double>(labels.size(0));
  auto positives = (labels > 0).to(torch::kFloat32);
  auto negatives = (labels == 0).to(torch::kFloat32);
  auto pos_normalizer = positives.sum(1, /*keepdim=*/true).clamp_min(1.0);  // per frame
  // Per-anchor loss weights (a pseudo label's confidence on its positives; 1 on negatives); the
  // normaliser stays the count of positives, as OpenPCDet's, so weights < 1 lower the loss.
  auto w = targets.weights.defined() ? targets.weights : torch::ones_like(positives);

  // Sigmoid focal loss (OpenPCDet SigmoidFocalClassificationLoss).
  auto cls_weights = (positives + negatives) * w / pos_normalizer;
  auto x = out.cls.squeeze(-1);
  auto t = positives;
  auto p = torch::sigmoid(x);
  auto alpha_w = t * o.focal_alpha + (1 - t) * (1 - o.focal_alpha);
  auto pt = t * (1 - p) + (1 - t) * p;
  auto focal_w = alpha_w * torch::pow(pt, o.focal_gamma);
  auto bce = torch::clamp_min(x, 0) - x * t + torch::log1p(torch::exp(-torch::abs(x)));
  auto cls_loss = (focal_w * bce * cls_weights).sum() / B;

  // Smooth-L1 on the residuals with the yaw as a sin-difference (OpenPCDet add_sin_difference).
  auto reg_weights = positives * w / pos_normalizer;
  auto pred = out.box;
  auto tgt = targets.box_targets;
  auto ps = pred.narrow(-1, 6, 1), ts = tgt.narrow(-1, 6, 1);
  auto pred_s = torch::cat({pred.narrow(-1, 0, 6), torch::sin(ps) * torch::cos(ts)}, -1);
  auto tgt_s = torch::cat({tgt.narrow(-1, 0, 6), torch::cos(ps) * torch::sin(ts)}, -1);
  auto diff = torch::abs(pred_s - tgt_s);
  const double beta = o.smooth_l1_beta;
  auto sl1 = torch::where(diff < beta, 0.5 * diff * diff / beta, diff - 0.5 * beta);
  auto box_loss = (sl1.sum(-1) * reg_weights).sum() / B;

  // Direction classifier: cross-entropy on positives.
  auto logp = torch::log_softmax(out.dir, -1);
  auto nll = -logp.gather(-1, targets.dir_targets.unsqueeze(-1)).squeeze(-1);
  auto dir_loss = (nll * reg_weights).sum() / B;

  LossBreakdown r;
  r.cls = cls_loss * o.cls_weight;
  r.box = box_loss * o.box_weight;
  r.dir = dir_loss * o.dir_weight;
  r.total = r.cls + r.box + r.dir;
  r.num_positive = positives.sum().item<std::int64_t>();
  return r;
}

std::vector<DetectedBox> post_process(const HeadOutput& out, const Anchors& anchors, int b,
                                      const PostOptions& o, double dir_offset_rad) {
  torch::NoGradGuard no_grad;
  TORCH_CHECK(out.cls.size(1) == anchors.size(), "post_process: anchors do not match the output");
  auto scores_all = torch::sigmoid(out.cls[b].to(torch::kCPU).to(torch::kFloat32));  // K×C
  auto [scores, classes] = scores_all.max(-1);
  auto keep = (scores >= o.score_threshold).nonzero().squeeze(1);
  if (keep.size(0) == 0) return {};
  auto kept_scores = scores.index_select(0, keep);
  if (keep.size(0) > o.pre_nms_top_k) {
    auto top = kept_scores.topk(o.pre_nms_top_k);
    keep = keep.index_select(0, std::get<1>(top));
    kept_scores = std::get<0>(top);
  }
  auto resid = out.box[b].to(torch::kCPU).to(torch::kFloat32).index_select(0, keep);
  auto boxes = decode_boxes(resid, anchors.boxes.index_select(0, keep)).contiguous();
  auto dir_labels = out.dir[b].to(torch::kCPU).index_select(0, keep).argmax(-1);
  // OpenPCDet: put the yaw in [offset, offset + π) and let the direction bin pick the half-turn.
  auto yaw = boxes.select(1, 6);
  auto rot = yaw - dir_offset_rad;
  auto dir_rot = rot - torch::floor(rot / std::numbers::pi) * std::numbers::pi;
  boxes.select(1, 6).copy_(dir_rot + dir_offset_rad + std::numbers::pi * dir_labels.to(torch::kFloat32));
  auto cls_kept = classes.index_select(0, keep);

  const std::int64_t n = keep.size(0);
  std::vector<core::Box3D> list(n);
  std::vector<float> sc(n);
  auto acc = boxes.accessor<float, 2>();
  auto sacc = kept_scores.accessor<float, 1>();
  for (std::int64_t i = 0; i < n; ++i) {
    list[i] = core::Box3D{acc[i][0], acc[i][1], acc[i][2], acc[i][3],
                          acc[i][4], acc[i][5], acc[i][6]}.normalized();
    sc[i] = sacc[i];
  }
  core::NmsOptions nms;
  nms.iou_threshold = o.nms_iou;
  nms.max_output = static_cast<std::size_t>(o.max_detections);
  const auto kept = core::rotated_nms(list, sc, nms);
  std::vector<DetectedBox> result;
  result.reserve(kept.size());
  for (std::size_t i : kept) {
    result.push_back({list[i], sc[i], static_cast<int>(cls_kept[i].item<std::int64_t>())});
  }
  return result;
}

std::vector<std::vector<DetectedBox>> post_process(const HeadOutput& out, const Anchors& anchors,
                                                   const DetectorConfig& config) {
  std::vector<std::vector<DetectedBox>> all;
  for (int b = 0; b < out.cls.size(0); ++b) {
    all.push_back(post_process(out, anchors, b, config.post, config.loss.dir_offset_rad));
  }
  return all;
}

}  // namespace lde::nn
