"""Geometry: the camera model, frames and transforms, 3D boxes, rotated IoU, points and planes."""
