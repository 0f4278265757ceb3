# PointPillars profile `tiny` (unit tests and the CI smoke test). docs/detector.md; every key is
# optional (defaults in include/lde/nn/config.hpp) and validated on load.
name: tiny
pillar:
  voxel_size_m: 1.6          # pillar edge (docs/detector.md#profiles)
  z_min_m: -3.0               # vertical extent, sensor frame (OpenPCDet / OpenCOOD)
  z_max_m: 1.0
  max_points_per_pillar: 32   # Lang et al.
  max_pillars: 8000            # per frame; more are dropped (logged)
pfn:
  out_channels: 16           # C0
backbone:
  layer_nums: [1, 1, 1]
  layer_strides: [2, 2, 2]
  num_filters: [16, 32, 64]
  upsample_strides: [1, 2, 4]
  num_upsample_filters: [32, 32, 32]
anchor:
  length_m: 3.9               # vehicle anchor (OpenPCDet Car)
  width_m: 1.6
  height_m: 1.56
  z_center_m: -1.0
  rotations_rad: [0.0, 1.5707963267948966]
target:
  pos_iou: 0.6
  neg_iou: 0.45
  force_best_anchor: true
loss:
  focal_alpha: 0.25
  focal_gamma: 2.0
  smooth_l1_beta: 0.1111111111111111
  cls_weight: 1.0
  box_weight: 2.0
  dir_weight: 0.2
  dir_offset_rad: 0.7853981633974483
post:
  score_threshold: 0.1        # OpenCOOD
  nms_iou: 0.15               # OpenCOOD
  pre_nms_top_k: 1000
  max_detections: 100
train:
  lr: 0.002                   # Adam (OpenCOOD point_pillar)
  weight_decay: 0.0001
  grad_clip_norm: 10.0
  batch_size: 2
  seed: 0
  checkpoint_every_steps: 200
  augment:
    enabled: true
    flip_y: true
    rotation_rad: 0.7853981633974483
    scale_min: 0.95
    scale_max: 1.05
