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
