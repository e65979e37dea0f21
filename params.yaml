data:
  name: synthetic
  root: data/raw/synthetic
  splits:
  - train
  - val
  - test
  synth:
    seed: 0
    n_train: 200
    n_val: 260
    n_test: 10
    scale: 0.5
    cars_min: 2
    cars_max: 10
    vans_min: 0
    vans_max: 2
    trucks_min: 0
    trucks_max: 1
    pedestrians_min: 0
    pedestrians_max: 6
    cyclists_min: 0
    cyclists_max: 3
    min_distance: 4.0
    max_distance: 75.0
    train_near_cars: 1
    near_distance: 8.0
    label_max_distance: 70.0
    min_height_px: 20.0
    min_visible_fraction: 0.1
    visible_full: 0.9
    visible_partly: 0.5
    ground_pitch_std_deg: 0.8
    ground_roll_std_deg: 0.4
    camera_height: 1.65
    lidar_azimuth_step_deg: 0.17
    lidar_fov_deg: 360.0
    lidar_max_range: 120.0
    lidar_range_noise: 0.02
    lidar_dropout: 0.05
    image_noise: 2.0
    exposure_jitter: 0.04
    blur_sigma: 0.5
profile:
  name: cpu_small
  workers: 2
  shard_mb: 256
  stereo_groups:
  - car
  stereo:
    width: 0.25
    tree_levels:
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    decoder_channels: 128
    epochs: 30
    batch_size: 4
    lr: 0.0005
    milestones: []
    gamma: 0.5
    crop:
    - 128
    - 384
    swap_flip: true
    grad_clip: 5.0
    warmup_steps: 50
    lr_schedule: cosine
    level_diagnostic_frames: 4
    first_level: 1
    levels: 4
    shared_epochs: 15
    ema_decay: 0.99
    checkpoint_every: 50
    log_every: 5
    num_workers: 0
    val_frames: 12
    nproc: 1
    device: cpu
  seg:
    width: 0.25
    levels: 4
    input_scale: 0.5
    epochs: 20
    batch_size: 4
    lr: 0.002
    milestones:
    - 16
    gamma: 0.3
    crop:
    - 128
    - 256
    fg_weight: 2.0
    class_balance: 0.5
    class_weight_cap: 10.0
    focus_crop: 0.0
    focus_classes:
    - Pedestrian
    - Cyclist
    checkpoint_every: 50
    log_every: 5
    num_workers: 0
    val_frames: 12
    device: cpu
  detector:
    num_points: 4096
    width: 0.5
    sa_npoints:
    - 1024
    - 256
    - 64
    - 16
    sa_nsamples:
    - 16
    - 32
    roi_points: 512
    rcnn_npoints:
    - 64
    - 16
    rcnn_nsample: 16
    rois_per_frame: 32
    gt_sample_range:
    - 10
    - 15
    rpn:
      epochs: 16
      batch_size: 4
      lr: 0.002
    rcnn:
      epochs: 28
      batch_size: 4
      lr: 0.002
    checkpoint_every: 50
    log_every: 5
    num_workers: 0
    nproc: 2
    device: cpu
    threads: 0
    cache_mb: 2048
stereo:
  name: hd3_split
  model:
    split: true
    confidence: pair
    corr_range:
    - 4
    - 4
    - 4
    - 4
    - 4
    - 4
    fuse_embeddings: false
  loss:
    lambda_fg: 0.7
    alpha: 0.01
    level_weights:
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    pc_beta: 1.0
    decomposition: predicted
    fg_depth_weight: 0.5
  init_checkpoint: null
  sync_split_decoders: false
masks:
  name: learned
  store: data/derived/masks_pred.zarr
  run_segment:
  - learned
  run_external: []
  external_dir: null
clouds:
  source: stereo
  lidar_channel: one
  depth_noise: none
  depth_noise_px: 0.0
  min_confidence: 0.0
  instance_fit: none
  instance_fit_min_pixels: 20
  min_disparity: 1.0
  max_depth: 80.0
  x_range:
  - -40.0
  - 40.0
  y_range:
  - -1.0
  - 3.0
  z_range:
  - 0.0
  - 70.4
  ground_tau: 0.2
  camera_height: 1.65
  region: auto
  horizon_margin_px: 0.0
  prior_band: 0.6
  fit_max_depth: 40.0
  max_fit_points: 4000
  ransac_threshold: 0.1
  ransac_iterations: 100
  min_inliers: 100
  max_tilt_deg: 10.0
detector:
  name: pointrcnn
  use_confidence: true
  sampling: pointrcnn
  far_depth: 40.0
  foreground_share: 0.0
  sa_radii:
  - - 0.1
    - 0.5
  - - 0.5
    - 1.0
  - - 1.0
    - 2.0
  - - 2.0
    - 4.0
  loc_scope: 3.0
  loc_bin_size: 0.5
  num_head_bin: 12
  pool_extra_width: 1.0
  rcnn_radii:
  - 0.2
  - 0.4
  rcnn_loc_scope: 1.5
  rcnn_loc_bin_size: 0.5
  rcnn_num_head_bin: 9
  depth_normalizer: 70.0
  seg_threshold: 0.3
  focal_alpha: 0.25
  focal_gamma: 2.0
  targets:
    gt_extra_width: 0.2
    fg_ratio: 0.5
    reg_fg_thresh: 0.55
    cls_fg_thresh: 0.6
    cls_bg_thresh: 0.45
    cls_bg_thresh_lo: 0.05
    hard_bg_ratio: 0.8
    roi_jitter: true
  augment:
    rotation: 0.17453292519943295
    scale:
    - 0.95
    - 1.05
    flip: true
    gt_sampling: true
    gt_sample_min_points: 5
    gt_sample_tries: 100
    hard_fraction: 0.6
    hard_max_points: 100
  train_proposals:
    pre_nms: 9000
    post_nms: 512
    nms_threshold: 0.85
    split_depth: 40.0
    max_depth: 80.0
    near_fraction: 0.7
  test_proposals:
    pre_nms: 9000
    post_nms: 100
    nms_threshold: 0.8
    split_depth: 40.0
    max_depth: 80.0
    near_fraction: 0.7
  score_threshold: 0.3
  final_nms: 0.1
  optim:
    div_factor: 10.0
    pct_start: 0.4
    moms:
    - 0.95
    - 0.85
    weight_decay: 0.001
    grad_clip: 1.0
seed: 0
fanout:
  shards:
  - 0
paths:
  synthetic_root: data/raw/synthetic
  frames: data/derived/frames.zarr
  depth_gt: data/derived/depth_gt.zarr
  masks_gt: data/derived/masks_gt.zarr
  disparity_dir: data/derived/disparity
  logs_dir: data/logs
  metrics_dir: data/metrics
  plots_dir: data/plots
  stereo_models: data/models/stereo
  checkpoints_dir: data/checkpoints
  seg_model: data/models/seg.pt
  clouds_dir: data/derived/clouds
  export_dir: data/derived/kitti_export
  detector_models: data/models/detector
  detections_dir: data/derived/detections
  detection_results: data/derived/kitti_results
class_groups:
  car:
  - Car
  ped_cyc:
  - Pedestrian
  - Cyclist
depth_gt:
  method: multiscale
  min_depth: 0.1
  fast:
    max_depth: 100.0
    custom_kernel: DIAMOND_KERNEL_5
    extrapolate: false
    blur_type: bilateral
  multiscale:
    max_depth: 100.0
    dilation_kernel_far: CROSS_KERNEL_3
    dilation_kernel_med: CROSS_KERNEL_5
    dilation_kernel_near: CROSS_KERNEL_7
    extrapolate: false
    blur_type: bilateral
mask_gt:
  lift: 0.05
stereo_eval:
  gt: sparse
  far_depth: 20.0
  confidence_bin: 0.05
  d1_abs_px: 3.0
  d1_rel: 0.05
  distance_bands:
  - 20.0
  - 40.0
  sgbm:
    num_disparities: 64
    block_size: 9
    p1_scale: 8
    p2_scale: 24
    uniqueness_ratio: 2
    disp12_max_diff: 1
    speckle_window_size: 100
    speckle_range: 2
    mode: sgbm
segment:
  min_area: 10
export_clouds:
  files: hardlink
submission:
  name: cg_stereo
  dir: data/submission
report:
  dir: data/report
  bev_frames: 2
