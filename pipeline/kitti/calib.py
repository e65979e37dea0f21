"""KITTI object calibration files (``calib/NNNNNN.txt``): reading and writing :class:`Calibration` records.

A KITTI object calib file has seven lines ``KEY: v1 v2 ...``:

====================  =======  ===================================================================
key                   shape    meaning
====================  =======  ===================================================================
``P0`` .. ``P3``      (3, 4)   projection matrices of the rectified cameras (0/1 grey, 2/3 colour);
                               they map rect-camera-frame points (of camera 0) to pixels of camera i
``R0_rect``           (3, 3)   rotation from the unrectified camera-0 frame to the rect frame
``Tr_velo_to_cam``    (3, 4)   rigid transform Velodyne frame -> unrectified camera-0 frame (metres)
``Tr_imu_to_velo``    (3, 4)   rigid transform IMU/GPS frame -> Velodyne frame (metres)
====================  =======  ===================================================================

Some files in the wild write ``R_rect`` / ``Tr_velo_cam`` / ``Tr_imu_velo``; they are accepted as
aliases. The camera model itself is :mod:`pipeline.geometry.calibration`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.geometry.calibration import CALIB_ARRAY_SIZE, MATRIX_SHAPES, Calibration
from pipeline.kitti.errors import KittiFormatError

__all__ = ["CALIB_ARRAY_SIZE", "REQUIRED_KEYS", "Calibration", "format_calib", "parse_calib", "read_calib", "write_calib"]

_ALIASES = {"R_rect": "R0_rect", "Tr_velo_cam": "Tr_velo_to_cam", "Tr_imu_velo": "Tr_imu_to_velo"}
# Every stage needs the colour cameras and the LiDAR extrinsics; the rest are optional.
REQUIRED_KEYS = ("P2", "P3", "R0_rect", "Tr_velo_to_cam")


def _defaults() -> dict[str, np.ndarray]:
    eye34 = np.hstack([np.eye(3), np.zeros((3, 1))])
    return {"P0": eye34, "P1": eye34, "Tr_imu_to_velo": eye34}


def parse_calib(text: str, source: str) -> Calibration:
    """Parse the text of a KITTI calib file; ``source`` names the file in error messages."""
    values: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        if ":" not in line:
            raise KittiFormatError(source, f"line {lineno} has no 'KEY:' prefix")
        key, _, rest = line.partition(":")
        key = _ALIASES.get(key.strip(), key.strip())
        if key not in MATRIX_SHAPES:
            continue  # unknown keys (e.g. R_rect_00 of raw recordings) are ignored
        try:
            numbers = np.array([float(tok) for tok in rest.split()], dtype=np.float64)
        except ValueError as exc:
            raise KittiFormatError(source, f"line {lineno} ({key}) has a non-numeric value: {exc}") from None
        shape = MATRIX_SHAPES[key]
        if numbers.size != shape[0] * shape[1]:
            raise KittiFormatError(
                source, f"{key} has {numbers.size} values, expected {shape[0] * shape[1]} ({shape})"
            )
        if not np.all(np.isfinite(numbers)):
            raise KittiFormatError(source, f"{key} has non-finite values")
        values[key] = numbers.reshape(shape)
    missing = [k for k in REQUIRED_KEYS if k not in values]
    if missing:
        raise KittiFormatError(source, f"calibration is missing {', '.join(missing)}")
    merged = {**_defaults(), **values}
    return Calibration(**merged)


def read_calib(path: str | Path) -> Calibration:
    """Read a KITTI calib file. Raises :class:`KittiFormatError` naming the file on any defect."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise KittiFormatError(path, "file not found") from None
    except UnicodeDecodeError:
        raise KittiFormatError(path, "not a text file") from None
    return parse_calib(text, str(path))


def format_calib(calib: Calibration) -> str:
    """KITTI text for ``calib`` (full float precision, ``%.12e``)."""
    lines = []
    for key in MATRIX_SHAPES:
        vals = " ".join(f"{v:.12e}" for v in getattr(calib, key).ravel())
        lines.append(f"{key}: {vals}")
    return "\n".join(lines) + "\n"


def write_calib(path: str | Path, calib: Calibration) -> None:
    """Write ``calib`` in the KITTI object calib format."""
    Path(path).write_text(format_calib(calib))
