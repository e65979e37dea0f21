"""Reading one whole KITTI object frame (images, calibration, LiDAR, labels, extras), validated."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.geometry.frames import stereo_baseline, velo_to_rect
from pipeline.kitti.calib import Calibration, read_calib
from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.images import read_image, read_label_map
from pipeline.kitti.labels import Labels, read_labels
from pipeline.kitti.layout import KittiRoot
from pipeline.kitti.planes import read_plane
from pipeline.kitti.velodyne import read_velodyne

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: str | Path) -> tuple[int, int]:
    """(H, W) of a PNG from its header, without decoding. Raises KittiFormatError naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            head = f.read(24)
    except FileNotFoundError:
        raise KittiFormatError(path, "file not found") from None
    if len(head) < 24 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise KittiFormatError(path, "not a PNG file (bad header)")
    width, height = struct.unpack(">II", head[16:24])
    return int(height), int(width)


@dataclass
class KittiFrame:
    """One frame. ``left``/``right`` (H, W, 3) uint8 RGB; ``lidar_rect`` (M, 4) float32 (x, y, z rect
    frame metres, reflectance); ``labels`` None for the test split; ``plane`` (4,) rect frame or None;
    ``semantic`` (H, W) uint8 Cityscapes train ids or None."""

    frame: str
    left: np.ndarray
    right: np.ndarray
    calib: Calibration
    lidar_rect: np.ndarray
    labels: Labels | None
    plane: np.ndarray | None
    semantic: np.ndarray | None


def stereo_pair_size(root: KittiRoot, split: str, frame: str) -> tuple[int, int]:
    """(H, W) of a frame's images, raising if image_2 and image_3 differ in size."""
    left, right = root.image_2(split, frame), root.image_3(split, frame)
    hl, hr = png_size(left), png_size(right)
    if hl != hr:
        raise KittiFormatError(left, f"left image is {hl[0]}x{hl[1]} but {right} is {hr[0]}x{hr[1]}", frame=frame)
    return hl


def read_frame(root: KittiRoot, split: str, frame: str, with_plane: bool, with_semantic: bool) -> KittiFrame:
    """Read and validate every file of ``frame``; any defect raises KittiFormatError naming frame and file."""
    try:
        left = read_image(root.image_2(split, frame))
        right = read_image(root.image_3(split, frame))
        if left.shape != right.shape:
            raise KittiFormatError(root.image_3(split, frame),
                                   f"right image shape {right.shape} differs from left {left.shape}")  # fmt: skip
        calib_path = root.calib(split, frame)
        calib = read_calib(calib_path)
        try:
            stereo_baseline(calib)
        except ValueError as exc:
            raise KittiFormatError(calib_path, str(exc)) from None
        scan = read_velodyne(root.velodyne(split, frame))
        lidar = np.empty((len(scan), 4), np.float32)
        lidar[:, :3] = velo_to_rect(scan, calib) if len(scan) else np.zeros((0, 3))
        lidar[:, 3] = scan[:, 3]
        labels = read_labels(root.label_2(split, frame)) if root.has_labels(split) else None
        plane = read_plane(root.plane(split, frame)) if with_plane else None
        semantic = None
        if with_semantic:
            semantic = read_label_map(root.semantic(split, frame))
            if semantic.shape != left.shape[:2] or semantic.dtype != np.uint8:
                raise KittiFormatError(root.semantic(split, frame),
                                       f"label map {semantic.shape} {semantic.dtype} does not match the "
                                       f"{left.shape[:2]} uint8 image")  # fmt: skip
    except KittiFormatError as exc:
        if exc.frame is None:
            raise KittiFormatError(exc.path, exc.problem, frame=frame) from None
        raise
    return KittiFrame(frame, left, right, calib, lidar, labels, plane, semantic)
