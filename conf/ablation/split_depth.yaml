# @package _global_
# Ablation row 2: split foreground/background decoders, no point-cloud loss, no confidence channel.
defaults:
  - override /stereo: hd3_split
stereo:
  loss:
    alpha: 0.0
detector:
  use_confidence: false
