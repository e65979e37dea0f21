# @package _global_
# Ablation row 3: split decoders with the point-cloud loss L_pc, no confidence channel.
defaults:
  - override /stereo: hd3_split
detector:
  use_confidence: false
