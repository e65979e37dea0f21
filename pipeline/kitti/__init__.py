"""KITTI object format: calib, labels, velodyne, images, planes, ImageSets, ingest into zarr."""
