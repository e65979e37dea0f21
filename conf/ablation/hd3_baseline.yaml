# @package _global_
# Ablation row 1: the original HD3 (one decoder, uniform KL over all pixels, no point-cloud loss), its
# point cloud fed to the detector without the confidence channel.
defaults:
  - override /stereo: hd3_single
stereo:
  loss:
    lambda_fg: null
    alpha: 0.0
    fg_depth_weight: 0.0
detector:
  use_confidence: false
