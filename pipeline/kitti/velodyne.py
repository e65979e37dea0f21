"""KITTI Velodyne scans (``velodyne/NNNNNN.bin``): little-endian float32 records (x, y, z, reflectance).

Coordinates are in the Velodyne frame (x forward, y left, z up; metres), reflectance in [0, 1].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.kitti.errors import KittiFormatError

RECORD_BYTES = 16  # 4 x float32


def read_velodyne(path: str | Path) -> np.ndarray:
    """Read a scan as (N, 4) float32 ``(x, y, z, reflectance)``, velo frame, metres.

    Raises :class:`KittiFormatError` naming the file if it is missing, its size is not a multiple of 16
    bytes (a truncated download), or it holds non-finite values.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise KittiFormatError(path, "file not found") from None
    if len(raw) % RECORD_BYTES:
        raise KittiFormatError(
            path, f"size {len(raw)} bytes is not a multiple of {RECORD_BYTES} (truncated velodyne scan?)"
        )
    points = np.frombuffer(raw, dtype="<f4").reshape(-1, 4).astype(np.float32)
    if not np.all(np.isfinite(points)):
        raise KittiFormatError(path, "scan holds non-finite values")
    return points


def write_velodyne(path: str | Path, points: np.ndarray) -> None:
    """Write (N, 4) points ``(x, y, z, reflectance)`` (velo frame, metres) as a KITTI .bin file."""
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 4:
        raise ValueError(f"velodyne points must have shape (N, 4), got {p.shape}")
    Path(path).write_bytes(p.astype("<f4").tobytes())
