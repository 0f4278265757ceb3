name: tiny
pillar:
  voxel_size_m: 1.6000000000000001
  z_min_m: -3
  z_max_m: 1
  max_points_per_pillar: 32
  max_pillars: 8000
  threads: 0
pfn:
  out_channels: 16
backbone:
  layer_nums: [1, 1, 1]
  layer_strides: [2, 2, 2]
  num_filters: [16, 32, 64]
  upsample_strides: [1, 2, 4]
  num_upsample_filters: [32, 32, 32]
anchor:
  length_m: 3.8999999999999999
  width_m: 1.6000000000000001
  height_m: 1.5600000000000001
  z_center_m: -1
  rotations_rad: [0, 1.5707963267948966]
target:
  pos_iou: 0.59999999999999998
  neg_iou: 0.45000000000000001
  force_best_anchor: true
loss:
  focal_alpha: 0.25
  focal_gamma: 2
  smooth_l1_beta: 0.1111111111111111
  cls_weight: 1
  box_weight: 2
  dir_weight: 0.20000000000000001
  dir_offset_rad: 0.78539816339744828
post:
  score_threshold: 0.10000000000000001
  nms_iou: 0.14999999999999999
  pre_nms_top_k: 1000
  max_detections: 100
train:
  lr: 0.002
  weight_decay: 0.0001
  grad_clip_norm: 10
  batch_size: 2
  seed: 0
  checkpoint_every_steps: 200
  augment:
    enabled: true
    flip_y: true
    rotation_rad: 0.78539816339744828
    scale_min: 0.94999999999999996
    scale_max: 1.05
