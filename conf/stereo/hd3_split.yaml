# HD3 stereo (Yin, Darrell, Yu 2019) with split foreground/background density decoders (the paper's
# Sec. III-B). Network sizes and the training schedule come from the profile (profile.stereo).
name: hd3_split
model:
  split: true
  confidence: pair          # pair: mass of the decoded bin pair (HD3) | max: largest bin
  corr_range: [4, 4, 4, 4, 4, 4]   # correlation radius per level, coarse to fine (9 bins each)
  fuse_embeddings: false    # each split decoder keeps its own density-embedding chain
# L = lambda_fg L_fg + (1 - lambda_fg) L_bg + alpha L_pc. The paper does not publish lambda_fg or alpha;
# these are our choices. lambda_fg: null weights every valid pixel alike (the original HD3 loss).
# alpha: 0.01 led 0 and 0.1 on car absRel, EPE and D1 at seeds 0 and 1 (docs/experiments/ablation-rows.md).
loss:
  lambda_fg: 0.7
  alpha: 0.01
  level_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
  pc_beta: 1.0              # smooth-L1 transition of L_pc, metres
  decomposition: predicted  # GT residuals relative to the predicted coarser levels (as HD3 trains)
  # L_fg weights each foreground pixel by depth ** p (0: alike, as the paper). Car pixels per object fall
  # as 1 / depth^2, so with p = 0 the near cars outvote the far ones and the foreground decoder
  # collapses onto near disparities (benchmarks/diag_stereo_decoders.py); p = 0.5 removes the collapse.
  fg_depth_weight: 0.5
init_checkpoint: null       # a published HD3 stereo checkpoint to start from (both decoders get its weights)
sync_split_decoders: false # both split decoder chains start from the same initial weights (the paper)
