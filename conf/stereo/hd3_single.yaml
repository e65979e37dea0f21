# The unsplit HD3 baseline (first row of the paper's ablation table).
name: hd3_single
split: false
