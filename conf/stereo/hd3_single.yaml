# The unsplit HD3 baseline (first row of the paper's ablation table): one density decoder.
defaults:
  - hd3_split
  - _self_
name: hd3_single
model:
  split: false
