"""Foreground masks: GT instance masks from 3D labels, segmentation network, external label maps."""
