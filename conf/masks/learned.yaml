# Masks predicted by the segmentation network (stages train_seg / segment).
name: learned
