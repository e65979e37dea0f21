# @package _global_
# Table V row "labelled masks": the full CG-Stereo configuration with the ORACLE test-time masks (GT masks
# projected from the 3D labels, stage mask_gt) in place of the learned ones. The other Table V row,
# "estimated masks", is ablation=none (masks=learned, the default). The stereo models are trained on GT
# masks either way, so only infer_stereo onwards re-runs.
defaults:
  - override /masks: labels
