data:
  name: synthetic
  root: data/raw/synthetic
  splits:
  - train
  - val
  synth:
    seed: 0
    n_train: 160
    n_val: 80
    n_test: 0
    scale: 0.5
profile:
  name: cpu_small
  workers: 2
  shard_mb: 256
  stereo_groups:
  - car
stereo:
  name: hd3_split
  split: true
masks:
  name: labels
detector:
  name: pointrcnn
  use_confidence: true
seed: 0
paths:
  synthetic_root: data/raw/synthetic
  frames: data/derived/frames.zarr
  depth_gt: data/derived/depth_gt.zarr
  masks_gt: data/derived/masks_gt.zarr
  disparity_dir: data/derived/disparity
  models_dir: data/models
  logs_dir: data/logs
  metrics_dir: data/metrics
  plots_dir: data/plots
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
