# ORACLE masks: the GT masks projected from the 3D labels (stage mask_gt), used at test time too --
# the paper's "labelled masks" upper bound (Table III). Every output of a run with them says so.
name: labels
store: ${paths.masks_gt}
run_segment: []
run_external: []
external_dir: null          # masks=external only: the folder of label-map PNGs
