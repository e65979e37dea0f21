"""Evaluation: KITTI object AP (devkit semantics), depth and stereo metrics."""
