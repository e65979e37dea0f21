# A smoke-test profile: every stage runs on a handful of frames in seconds (numbers mean nothing).
defaults:
  - cpu_small
  - _self_
name: tiny
workers: 1
stereo:
  width: 0.125
  epochs: 1
  batch_size: 2
  milestones: []
  crop: [64, 128]
  checkpoint_every: 2
  log_every: 1
  val_frames: 2
  shared_epochs: 0          # one epoch: split from the start
seg:
  width: 0.125
  levels: 3
  epochs: 1
  batch_size: 2
  milestones: []
  crop: [64, 128]
  checkpoint_every: 2
  log_every: 1
  val_frames: 2
detector:
  num_points: 1024
  width: 0.125
  sa_npoints: [256, 64, 32, 8]
  roi_points: 32
  rcnn_npoints: [8, 4]
  rcnn_nsample: 8
  rois_per_frame: 8
  gt_sample_range: [1, 3]
  rpn:
    epochs: 1
    batch_size: 2
  rcnn:
    epochs: 1
    batch_size: 2
  checkpoint_every: 2
  log_every: 1
