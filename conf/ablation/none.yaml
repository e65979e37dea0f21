# @package _global_
# No ablation: the full CG-Stereo configuration.
