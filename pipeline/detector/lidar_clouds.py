"""Whole-scan LiDAR clouds in the CLOUDS schema, for detector tests and the LiDAR check without masks.

The clouds stage (``clouds.source=lidar``) keeps the scan's foreground and ground points only; this
helper keeps every point of the scan inside the left image and PointRCNN's area scope (the classic
LiDAR upper bound), 4th channel 1 ("lidar_channel one"), ``kind`` 0 for points inside a GT box of
``classes`` and 1 otherwise, and the frames store's ground plane.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.detector.data import AREA_SCOPE
from pipeline.geometry.boxes import points_in_boxes
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import rect_to_image
from pipeline.kitti.labels import columns_to_labels
from pipeline.store import CLOUDS, FRAMES, StoreReader, StoreWriter

NOMINAL_PLANE = np.array([0.0, -1.0, 0.0, 1.65])


def lidar_cloud(points: np.ndarray, calib: Calibration, image_shape: tuple[int, int]) -> np.ndarray:
    """(M, 4) rect-frame scan -> (K, 4) points inside the image and the area scope, 4th channel 1."""
    uv, depth = rect_to_image(points[:, :3], calib.P2)
    h, w = image_shape
    with np.errstate(invalid="ignore"):
        ok = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    for k, (lo, hi) in enumerate(AREA_SCOPE):
        ok &= (points[:, k] >= lo) & (points[:, k] <= hi)
    out = np.array(points[ok], np.float32)
    out[:, 3] = 1.0
    return out


def write_lidar_clouds(
    frames: str | Path, out: str | Path, classes: list[str], splits: list[str] | None = None
) -> None:
    """Write ``out`` (CLOUDS schema, attrs source=lidar, lidar_channel=one) from the frames store's LiDAR."""
    fstore = StoreReader(frames, FRAMES)
    with StoreWriter(out, CLOUDS, producer="lidar_clouds",
                     attrs={"classes": list(classes), "source": "lidar", "lidar_channel": "one"}) as w:  # fmt: skip
        for split in splits or fstore.splits:
            fs = fstore.split(split)
            sw = w.split(split, fs.frame_ids)
            for i in range(len(fs)):
                calib = Calibration.from_array(fs.frame("calib", i))
                pts = lidar_cloud(fs.ragged("lidar", i), calib, fs.image_shape(i))
                kind = np.ones(len(pts), np.uint8)
                if fs.has("labels"):
                    labels = columns_to_labels(fs.ragged("labels", i, "values"), fs.ragged("labels", i, "type"))
                    boxes = labels.boxes()[np.isin(labels.type, classes)]
                    if len(boxes) and len(pts):
                        kind[points_in_boxes(pts[:, :3], boxes).any(axis=1)] = 0
                plane = np.asarray(fs.frame("plane", i), np.float64) if fs.has("plane") else NOMINAL_PLANE
                fallback = not np.all(np.isfinite(plane))
                n_fg = int((kind == 0).sum())
                sw.write(i, points={"values": pts, "kind": kind}, plane=NOMINAL_PLANE if fallback else plane,
                         plane_fallback=np.bool_(fallback),
                         counts=np.array([n_fg, len(pts) - n_fg, len(pts)], np.int64))  # fmt: skip
