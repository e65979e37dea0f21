# Masks from external per-pixel label maps (Cityscapes train ids, e.g. training/semantic/*.png).
name: external
