# Masks predicted by the segmentation network trained in the pipeline on the GT masks (stages train_seg,
# segment): the default test-time masks. Instances are connected components per predicted class.
name: learned
store: data/derived/masks_pred.zarr
run_segment: [learned]      # the segment stage runs (foreach over this list)
run_external: []
external_dir: null          # masks=external only: the folder of label-map PNGs
