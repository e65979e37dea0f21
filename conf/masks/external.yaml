# Masks from external per-pixel label maps (Cityscapes train ids, e.g. training/semantic/*.png; not yet in the graph).
name: external
store: data/derived/masks_external.zarr
