# The paper's schedule (Li, Ku, Waslander 2020, Sec. IV) on real KITTI with GPUs.
name: paper
workers: 8
shard_mb: 512
stereo_groups: [car, ped_cyc]
stereo:
  width: 1.0
  tree_levels: [1, 1, 1, 2, 2, 1, 1]   # DLA-34
  decoder_channels: 128
  epochs: 375
  batch_size: 32
  lr: 5.0e-4
  milestones: [125, 187, 250]
  gamma: 0.5
  crop: [320, 896]
  swap_flip: true
  grad_clip: null
  warmup_steps: 0
  lr_schedule: step
  level_diagnostic_frames: 4
  first_level: 0            # coarse pyramid levels not decoded (0: from stride 64 as published; 1: from 32)
  levels: null               # pyramid levels decoded from first_level on (null: down to the finest)
  shared_epochs: 0          # of epochs, first with one decoder that then starts both split ones (the paper pretrains on FlyingThings3D instead)
  ema_decay: null
  checkpoint_every: 500
  log_every: 20
  num_workers: 8
  val_frames: 200
  nproc: 8
  device: cuda
seg:
  width: 1.0
  levels: 4
  input_scale: 1.0
  epochs: 100
  batch_size: 16
  lr: 1.0e-3
  milestones: [60, 85]
  gamma: 0.1
  crop: [320, 896]
  fg_weight: 2.0
  class_balance: 0.5        # object classes also weighted (n_max / n_c) ** balance by train pixel counts
  class_weight_cap: 10.0    # upper bound of that factor
  focus_crop: 0.0           # probability of a crop centred on a pixel of focus_classes (small objects seen more often)
  focus_classes: [Pedestrian, Cyclist]
  checkpoint_every: 500
  log_every: 20
  num_workers: 8
  val_frames: 200
  device: cuda
detector:                   # the published PointRCNN (tools/cfgs/default.yaml; paper Sec. IV: RCNN 50 epochs)
  num_points: 16384
  width: 1.0
  sa_npoints: [4096, 1024, 256, 64]
  sa_nsamples: [16, 32]
  roi_points: 512
  rcnn_npoints: [128, 32]
  rcnn_nsample: 64
  rois_per_frame: 64
  gt_sample_range: [10, 15]
  rpn:
    epochs: 200
    batch_size: 16
    lr: 2.0e-3
  rcnn:
    epochs: 50
    batch_size: 4
    lr: 2.0e-3
  checkpoint_every: 500
  log_every: 20
  num_workers: 8
  nproc: 1
  device: cuda
  threads: 0
  cache_mb: 0               # the DataLoader's workers read ahead (a cache would be one per worker)
