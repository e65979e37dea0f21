# @package _global_
# No ablation: the full CG-Stereo configuration (ablation row 4: split decoders, L_pc, confidence).
