# PointRCNN (Shi, Wang, Li 2019) on the confidence-augmented pseudo-LiDAR clouds (paper Sec. III-E):
# the structure and method constants of the published tools/cfgs/default.yaml. Network sizes, point
# counts and schedules are in profile.detector (paper = published sizes, cpu_small = scaled down).
name: pointrcnn
use_confidence: true        # the cloud's 4th channel (stereo confidence) as a point feature (fed as c - 0.5)
sampling: pointrcnn         # input sampling to num_points: pointrcnn (every point at least far_depth deep, filled with
                            # nearer ones) | half_far (half the points from at least far_depth deep: the paper's, 20 m)
far_depth: 40.0             # m; the near/far split of the sampling rule
foreground_share: 0.0       # beyond the paper: up to this share of the sampled points from the foreground (the rule
                            # among them), the rest from the ground plane; 0: every point alike (the rule alone)
sa_radii: [[0.1, 0.5], [0.5, 1.0], [1.0, 2.0], [2.0, 4.0]]   # m, the 4 MSG set-abstraction levels
loc_scope: 3.0              # m; RPN bin-based x/z localisation
loc_bin_size: 0.5           # m
num_head_bin: 12            # RPN heading bins over 2 pi
pool_extra_width: 1.0       # m; RoI point pooling grows each RoI by this on every side
rcnn_radii: [0.2, 0.4]      # m, the RCNN's two set-abstraction levels (canonical frame)
rcnn_loc_scope: 1.5         # m
rcnn_loc_bin_size: 0.5      # m
rcnn_num_head_bin: 9        # over [-45, 45] deg (headings folded by a half turn)
depth_normalizer: 70.0      # m; RCNN depth feature ||p|| / 70 - 0.5
seg_threshold: 0.3          # RPN score above which a point is foreground (the RCNN's mask feature)
focal_alpha: 0.25
focal_gamma: 2.0
targets:
  gt_extra_width: 0.2       # m; RPN ignore band around each GT box
  fg_ratio: 0.5             # RCNN RoIs per frame: foreground share
  reg_fg_thresh: 0.55       # 3D IoU: foreground RoI, regressed
  cls_fg_thresh: 0.6        # 3D IoU above: class label 1
  cls_bg_thresh: 0.45       # below: label 0; between: ignored
  cls_bg_thresh_lo: 0.05    # hard background RoIs lie in [0.05, 0.45)
  hard_bg_ratio: 0.8
  roi_jitter: true          # foreground RoIs jittered (aug_roi_by_noise, "multiple")
augment:
  rotation: 0.17453292519943295   # rad (pi / 18), global rotation about y
  scale: [0.95, 1.05]
  flip: true                # x -> -x with probability 0.5
  gt_sampling: true         # paste GT objects of the train split's clouds (count: profile.detector.gt_sample_range)
  gt_sample_min_points: 5
  gt_sample_tries: 100
  hard_fraction: 0.6        # share of pasted objects drawn from the "hard" ones (<= hard_max_points points)
  hard_max_points: 100
train_proposals:            # RPN -> RCNN during RCNN training
  pre_nms: 9000
  post_nms: 512
  nms_threshold: 0.85       # axis-aligned BEV IoU
  split_depth: 40.0         # m; 70 % of each budget to boxes at depth (0, 40], 30 % to (40, 80]
  max_depth: 80.0
  near_fraction: 0.7
test_proposals:
  pre_nms: 9000
  post_nms: 100
  nms_threshold: 0.8
  split_depth: 40.0
  max_depth: 80.0
  near_fraction: 0.7
score_threshold: 0.3        # final RCNN score (probability)
final_nms: 0.1              # rotated BEV IoU
optim:                      # Adam, true weight decay, fastai one-cycle (max LR in profile.detector.*.lr)
  div_factor: 10.0
  pct_start: 0.4
  moms: [0.95, 0.85]
  weight_decay: 0.001
  grad_clip: 1.0
