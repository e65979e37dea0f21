"""KITTI images (``image_2``/``image_3`` PNGs) and label maps (``semantic`` PNGs)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.kitti.errors import KittiFormatError


def read_image(path: str | Path) -> np.ndarray:
    """Read a colour image as (H, W, 3) uint8 RGB. Raises :class:`KittiFormatError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise KittiFormatError(path, "file not found")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise KittiFormatError(path, "not a readable image (truncated or corrupt PNG?)")
    return np.ascontiguousarray(img[:, :, ::-1])


def write_image(path: str | Path, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    if not cv2.imwrite(str(path), np.ascontiguousarray(img[:, :, ::-1])):
        raise OSError(f"{path}: could not write image")


def read_label_map(path: str | Path) -> np.ndarray:
    """Read a single-channel label map (class ids) as (H, W) uint8/uint16."""
    path = Path(path)
    if not path.is_file():
        raise KittiFormatError(path, "file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise KittiFormatError(path, "not a readable image (truncated or corrupt PNG?)")
    if img.ndim != 2:
        raise KittiFormatError(path, f"label map must be single-channel, got shape {img.shape}")
    return img


def write_label_map(path: str | Path, labels: np.ndarray) -> None:
    """Write an (H, W) uint8 or uint16 label map as a single-channel PNG (lossless)."""
    lab = np.asarray(labels)
    if lab.ndim != 2 or lab.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"label map must be (H, W) uint8/uint16, got {lab.shape} {lab.dtype}")
    if not cv2.imwrite(str(path), lab):
        raise OSError(f"{path}: could not write label map")
