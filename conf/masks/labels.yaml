# Oracle foreground masks projected from the 3D labels (stage mask_gt), used at training and test time.
name: labels
store: ${paths.masks_gt}
