"""KITTI object calibration files (``calib/NNNNNN.txt``): the :class:`Calibration` record and its I/O.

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
aliases. Frame transforms themselves live in :mod:`pipeline.geometry.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pipeline.kitti.errors import KittiFormatError

_SHAPES: dict[str, tuple[int, int]] = {
    "P0": (3, 4),
    "P1": (3, 4),
    "P2": (3, 4),
    "P3": (3, 4),
    "R0_rect": (3, 3),
    "Tr_velo_to_cam": (3, 4),
    "Tr_imu_to_velo": (3, 4),
}
_ALIASES = {"R_rect": "R0_rect", "Tr_velo_cam": "Tr_velo_to_cam", "Tr_imu_velo": "Tr_imu_to_velo"}
# Every stage needs the colour cameras and the LiDAR extrinsics; the rest are optional.
REQUIRED_KEYS = ("P2", "P3", "R0_rect", "Tr_velo_to_cam")


@dataclass(frozen=True)
class Calibration:
    """One frame's KITTI calibration. All matrices float64; translations in metres, P in pixels.

    Attributes mirror the file keys: ``P0``..``P3`` (3, 4), ``R0_rect`` (3, 3), ``Tr_velo_to_cam``
    (3, 4), ``Tr_imu_to_velo`` (3, 4). Missing optional matrices (P0, P1, Tr_imu_to_velo) are read as
    identity-like defaults so files written by other tools still load.
    """

    P0: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    P3: np.ndarray
    R0_rect: np.ndarray
    Tr_velo_to_cam: np.ndarray
    Tr_imu_to_velo: np.ndarray

    def __post_init__(self) -> None:
        for key, shape in _SHAPES.items():
            value = np.asarray(getattr(self, key), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"Calibration.{key} must have shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"Calibration.{key} has non-finite entries")
            object.__setattr__(self, key, value)

    def as_array(self) -> np.ndarray:
        """The seven matrices flattened in file order into one (12*4 + 9 + 12*2,) = (81,) float64 row."""
        return np.concatenate([getattr(self, k).ravel() for k in _SHAPES])

    @classmethod
    def from_array(cls, row: np.ndarray) -> Calibration:
        """Inverse of :meth:`as_array`."""
        row = np.asarray(row, dtype=np.float64).ravel()
        if row.size != CALIB_ARRAY_SIZE:
            raise ValueError(f"calibration row must have {CALIB_ARRAY_SIZE} values, got {row.size}")
        values: dict[str, np.ndarray] = {}
        start = 0
        for key, shape in _SHAPES.items():
            n = shape[0] * shape[1]
            values[key] = row[start : start + n].reshape(shape)
            start += n
        return cls(**values)

    def scaled(self, scale_u: float, scale_v: float | None = None) -> Calibration:
        """Calibration for images resized by ``scale_u`` horizontally and ``scale_v`` vertically.

        Pixel coordinates of the resized image are ``u' = s_u * u`` (and likewise v), so the first
        row of every P is multiplied by ``s_u`` and the second by ``s_v``; the baseline in metres
        and all extrinsics are unchanged.
        """
        sv = scale_u if scale_v is None else scale_v
        s = np.diag([scale_u, sv, 1.0])
        return replace(self, P0=s @ self.P0, P1=s @ self.P1, P2=s @ self.P2, P3=s @ self.P3)


CALIB_ARRAY_SIZE = sum(a * b for a, b in _SHAPES.values())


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
        if key not in _SHAPES:
            continue  # unknown keys (e.g. R_rect_00 of raw recordings) are ignored
        try:
            numbers = np.array([float(tok) for tok in rest.split()], dtype=np.float64)
        except ValueError as exc:
            raise KittiFormatError(source, f"line {lineno} ({key}) has a non-numeric value: {exc}") from None
        shape = _SHAPES[key]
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
    for key in _SHAPES:
        vals = " ".join(f"{v:.12e}" for v in getattr(calib, key).ravel())
        lines.append(f"{key}: {vals}")
    return "\n".join(lines) + "\n"


def write_calib(path: str | Path, calib: Calibration) -> None:
    """Write ``calib`` in the KITTI object calib format."""
    Path(path).write_text(format_calib(calib))
