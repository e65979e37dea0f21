# Masks predicted by a segmentation network at test time (stages train_seg / segment: not yet in the graph).
name: learned
store: data/derived/masks_pred.zarr
