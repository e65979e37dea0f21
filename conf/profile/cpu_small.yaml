# Sized for the embedded synthetic data on 2 CPU cores: the whole pipeline in minutes.
name: cpu_small
workers: 2
shard_mb: 256
stereo_groups: [car]
stereo:
  width: 0.25               # channel multiplier of the published HD3 (1.0)
  tree_levels: [1, 1, 1, 1, 1, 1, 1]
  decoder_channels: 128     # at width 1.0 (scaled by width)
  # The schedule below was measured against the published structure on this data (docs/experiments/stereo-schedule-choice.md):
  # at 1/2 resolution the stride-64 level is 3 rows high and learns nothing, so decoding starts at
  # stride 32 and ends at stride 4 (4 levels, 0.57 s per step instead of 1.06 s), and the time saved
  # buys steps; cosine decay after a warm-up, clipping and a weight average replace the step LR.
  epochs: 30                # 1500 steps
  batch_size: 4
  lr: 5.0e-4
  milestones: []            # (lr_schedule step only)
  gamma: 0.5
  crop: [128, 384]          # pixels (h, w), multiples of 64
  swap_flip: true
  grad_clip: 5.0            # max total gradient L2 norm
  warmup_steps: 50          # linear LR warm-up; > 0 or lr_schedule cosine: the LR changes every step
  lr_schedule: cosine       # step: x gamma at the epoch milestones | cosine: decay to 0 over the run
  level_diagnostic_frames: 4  # val frames of the per-level EPE diagnostic in the training log
  first_level: 1            # coarse pyramid levels not decoded (0: from stride 64 as published; 1: from 32)
  levels: 4                 # pyramid levels decoded from first_level on (null: down to the finest)
  shared_epochs: 15         # of epochs: the first 15 train one decoder, which then starts both split decoders
                            # (the paper starts both from one pretrained HD3); measured: docs/experiments/split-vs-single.md
  ema_decay: 0.99           # validate and keep a moving average of the weights
  checkpoint_every: 50      # steps
  log_every: 5
  num_workers: 0
  val_frames: 12
  nproc: 1                  # > 1: torchrun with DistributedDataParallel
  device: cpu
seg:                        # the segmentation network of masks=learned (stage train_seg)
  width: 0.25               # channel multiplier of the U-Net (1.0: 32..512 channels, 7.8 M parameters)
  levels: 4                 # downsamplings
  input_scale: 0.5          # the network sees the image at half size (logits resized back): 1/4 of the compute
  epochs: 20                # 1000 steps: 226 s on one thread beside two other jobs (5 epochs: no pedestrian or cyclist pixel)
  batch_size: 4
  lr: 2.0e-3
  milestones: [16]
  gamma: 0.3
  crop: [128, 256]          # pixels (h, w)
  fg_weight: 2.0            # cross-entropy weight of object classes relative to background
  class_balance: 0.5        # object classes also weighted (n_max / n_c) ** balance by train pixel counts
  class_weight_cap: 10.0    # upper bound of that factor
  focus_crop: 0.0           # probability of a crop centred on a pixel of focus_classes (small objects seen more often)
  focus_classes: [Pedestrian, Cyclist]
  checkpoint_every: 50      # steps
  log_every: 5
  num_workers: 0
  val_frames: 12
  device: cpu
detector:                   # PointRCNN sizes and schedules (structure and constants in conf/detector)
  num_points: 4096          # input points per frame (published 16384)
  width: 0.5                # MLP width multiplier (1.0 = published)
  sa_npoints: [1024, 256, 64, 16]    # published 4096, 1024, 256, 64
  sa_nsamples: [16, 32]
  roi_points: 512           # points pooled per RoI (as published; 128 lost 12 AP3D at IoU 0.5 and 0.7 on LiDAR, docs/experiments/lidar-upper-bound.md)
  rcnn_npoints: [64, 16]    # RCNN set-abstraction centres (published 128, 32: over the 20-minute budget, docs/experiments/detector-earlier-runs.md)
  rcnn_nsample: 16          # (published 64; OpenPCDet 16)
  rois_per_frame: 32        # RCNN training RoIs per frame (published 64)
  gt_sample_range: [10, 15] # GT-sampling: randint(lo, hi) extra objects per frame (published 10..14)
  rpn:                      # 0.38 s per step of 4 frames incl. augmentation on 2 idle cores (nproc 2)
    epochs: 16              # 800 steps: fitting 8 frames showed 450 too few (benchmarks/diag_detector_fit.py);
                            # 1200 (and RCNN 400) gained nothing on the LiDAR upper bound (docs/experiments/lidar-upper-bound.md)
    batch_size: 4
    lr: 2.0e-3              # one-cycle maximum (published 0.002)
  rcnn:                     # 0.54 s per step of 4 frames (RPN forward included) on 2 idle cores (nproc 2)
    epochs: 28              # 1400 steps: 14 -> 28 raised the LiDAR upper bound's AP3D@0.7 from 27 to 59 (docs/experiments/lidar-upper-bound.md)
    batch_size: 4
    lr: 2.0e-3
  checkpoint_every: 50      # steps
  log_every: 5
  num_workers: 0
  nproc: 2                  # DDP over 2 processes of one thread each (the global batch of 4 split in 2): on
                            # 2 idle cores, steps 1.4x faster than one process on 2 threads (docs/experiments/detector-ddp.md)
  device: cpu
  threads: 0                # torch threads per process (0: OMP_NUM_THREADS where set, else every core; the
                            # launcher of nproc > 1 sets it to cores / nproc unless set)
  cache_mb: 2048            # train frames kept in memory per process after their first read (MiB; 0: read
                            # every epoch): the data path per sample 44 -> 15 ms (docs/experiments/detector-training-speed.md)
