#pragma once
// The detector profile (docs/detector.md): pillarization, network, anchors, targets, losses,
// post-processing and training settings of a PointPillars model. Loaded from
// configs/profiles/<name>.yaml, validated on load (a bad value throws ConfigError naming the key),
// and saved inside every checkpoint.

#include <filesystem>
#include <numbers>
#include <string>
#include <vector>

namespace lde::nn {

/// Pillarization (Lang et al., OpenPCDet pointpillar.yaml).
struct PillarOptions {
  double voxel_size_m = 0.4;       // pillar edge in x and y; profile (docs/detector.md#profiles)
  double z_min_m = -3.0;           // vertical extent of a pillar, sensor frame (OpenPCDet/OpenCOOD)
  double z_max_m = 1.0;            //   points outside [z_min, z_max) are dropped
  int max_points_per_pillar = 32;  // Lang et al. / OpenPCDet MAX_POINTS_PER_VOXEL
  int max_pillars = 32000;         // per frame; OpenCOOD max_voxel_train (extra pillars dropped, logged)
  int threads = 0;                 // worker threads for pillarization; 0 = hardware threads
};

/// Pillar feature net: Linear(10 -> C₀, no bias) → BatchNorm1d → ReLU → max over the pillar's points.
struct PfnOptions {
  int out_channels = 64;  // C₀; profile (docs/detector.md#profiles)
};

/// SECOND-style 2-D backbone (OpenPCDet BaseBEVBackbone).
struct BackboneOptions {
  std::vector<int> layer_nums{3, 5, 5};          // extra 3×3 convs per block; profile
  std::vector<int> layer_strides{2, 2, 2};       // stride of each block's first conv; pointpillar.yaml
  std::vector<int> num_filters{64, 128, 256};    // channels per block; profile
  std::vector<int> upsample_strides{1, 2, 4};    // transposed-conv stride per block; pointpillar.yaml
  std::vector<int> num_upsample_filters{128, 128, 128};  // channels per deblock; profile ("up")

  /// Output channels of the backbone (sum of num_upsample_filters).
  int out_channels() const;
  /// Input grid cells per output cell (layer_strides[0] / upsample_strides[0] · … = 2 by default).
  int output_stride() const;
  /// Input grid sizes must be multiples of this (product of layer_strides).
  int size_multiple() const;
};

/// One anchor size per class (v1: vehicle), at every output cell, at each rotation.
struct AnchorOptions {
  double length_m = 3.9;    // vehicle anchor l (OpenPCDet Car)
  double width_m = 1.6;     // vehicle anchor w
  double height_m = 1.56;   // vehicle anchor h
  double z_center_m = -1.0; // anchor centre height, sensor frame (OpenCOOD point_pillar anchor z)
  std::vector<double> rotations_rad{0.0, std::numbers::pi / 2};  // yaw 0 and π/2 (OpenPCDet)
};

/// Anchor ↔ ground-truth matching by rotated BEV IoU (OpenPCDet AxisAlignedTargetAssigner, rotated).
struct TargetOptions {
  double pos_iou = 0.6;   // IoU ≥ this: positive (OpenPCDet Car)
  double neg_iou = 0.45;  // IoU < this with every box: negative; between: ignored
  bool force_best_anchor = true;  // each GT's best anchor is positive even below pos_iou
};

/// Losses (OpenPCDet AnchorHeadSingle).
struct LossOptions {
  double focal_alpha = 0.25;          // sigmoid focal loss α
  double focal_gamma = 2.0;           // sigmoid focal loss γ
  double smooth_l1_beta = 1.0 / 9.0;  // smooth-L1 β on the box residuals
  double cls_weight = 1.0;            // classification loss weight
  double box_weight = 2.0;            // box regression loss weight
  double dir_weight = 0.2;            // direction classifier loss weight
  double dir_offset_rad = std::numbers::pi / 4;  // OpenPCDet DIR_OFFSET 0.78539
};

/// Decoding and post-processing.
struct PostOptions {
  double score_threshold = 0.1;  // keep boxes with sigmoid score ≥ this (OpenCOOD)
  double nms_iou = 0.15;         // rotated BEV NMS IoU (OpenCOOD)
  int pre_nms_top_k = 1000;      // best-scored boxes entering NMS per frame
  int max_detections = 100;      // boxes kept per frame after NMS
};

/// Data augmentation for pretraining (OpenPCDet DATA_AUGMENTOR without gt_sampling).
struct AugmentOptions {
  bool enabled = true;                 // on by default, `--no-augment` switches it off
  bool flip_y = true;                  // global flip across the x axis (y → −y), p = 0.5
  double rotation_rad = std::numbers::pi / 4;  // global rotation ~ U(−r, r); OpenPCDet [-0.785, 0.785]
  double scale_min = 0.95;             // global scaling ~ U(min, max); OpenPCDet [0.95, 1.05]
  double scale_max = 1.05;
};

/// Optimiser and loop.
struct TrainOptions {
  double lr = 0.002;             // Adam learning rate (OpenCOOD point_pillar.yaml)
  double weight_decay = 1e-4;    // Adam weight decay (OpenCOOD)
  double grad_clip_norm = 10.0;  // gradient norm clip (OpenPCDet GRAD_NORM_CLIP); 0 = off
  int batch_size = 2;            // frames per step
  unsigned long long seed = 0;   // seeds torch, the shuffle and the augmentation
  int checkpoint_every_steps = 200;  // also saved at the end of every epoch
  AugmentOptions augment;
};

/// A whole detector profile.
struct DetectorConfig {
  std::string name = "paper";
  PillarOptions pillar;
  PfnOptions pfn;
  BackboneOptions backbone;
  AnchorOptions anchor;
  TargetOptions target;
  LossOptions loss;
  PostOptions post;
  TrainOptions train;

  /// True when the two configs build the same network on the same inputs (pillars, PFN, backbone,
  /// anchors): the weights of one load into the other.
  bool same_architecture(const DetectorConfig& other) const;
};

/// Throws ConfigError(source, key, reason) for the first invalid value.
void validate(const DetectorConfig& config, const std::string& source = "");

/// Parses YAML text (every key optional; unknown keys are an error). `source` names it in errors.
DetectorConfig config_from_yaml(const std::string& yaml_text, const std::string& source);
/// Reads and validates a profile file; throws IoError / ConfigError.
DetectorConfig load_config(const std::filesystem::path& path);
/// The profile by name (`tiny`, `quick`, `paper`) from the configs/profiles directory, or a path
/// to a YAML file. The directory is $LDE_CONFIG_DIR/profiles when set, else the source tree's.
DetectorConfig load_profile(const std::string& name_or_path);
/// The config as YAML (round-trips through config_from_yaml).
std::string to_yaml(const DetectorConfig& config);

/// Directory holding the profiles (see load_profile).
std::filesystem::path profiles_dir();

}  // namespace lde::nn
