"""The camera model of one KITTI frame: rectified projection matrices and extrinsics (:class:`Calibration`).

========================  =======  ===============================================================
matrix                    shape    meaning
========================  =======  ===============================================================
``P0`` .. ``P3``          (3, 4)   projection matrices of the rectified cameras (0/1 grey, 2/3 colour);
                                   they map rect-camera-frame points (of camera 0) to pixels of camera i
``R0_rect``               (3, 3)   rotation from the unrectified camera-0 frame to the rect frame
``Tr_velo_to_cam``        (3, 4)   rigid transform Velodyne frame -> unrectified camera-0 frame (metres)
``Tr_imu_to_velo``        (3, 4)   rigid transform IMU/GPS frame -> Velodyne frame (metres)
========================  =======  ===============================================================

This module is the model only; the KITTI file format (``calib/NNNNNN.txt``) is read and written by
:mod:`pipeline.kitti.calib`, and frame transforms live in :mod:`pipeline.geometry.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

MATRIX_SHAPES: dict[str, tuple[int, int]] = {
    "P0": (3, 4),
    "P1": (3, 4),
    "P2": (3, 4),
    "P3": (3, 4),
    "R0_rect": (3, 3),
    "Tr_velo_to_cam": (3, 4),
    "Tr_imu_to_velo": (3, 4),
}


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
        for key, shape in MATRIX_SHAPES.items():
            value = np.asarray(getattr(self, key), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"Calibration.{key} must have shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"Calibration.{key} has non-finite entries")
            object.__setattr__(self, key, value)

    def as_array(self) -> np.ndarray:
        """The seven matrices flattened in file order into one (12*4 + 9 + 12*2,) = (81,) float64 row."""
        return np.concatenate([getattr(self, k).ravel() for k in MATRIX_SHAPES])

    @classmethod
    def from_array(cls, row: np.ndarray) -> Calibration:
        """Inverse of :meth:`as_array`."""
        row = np.asarray(row, dtype=np.float64).ravel()
        if row.size != CALIB_ARRAY_SIZE:
            raise ValueError(f"calibration row must have {CALIB_ARRAY_SIZE} values, got {row.size}")
        values: dict[str, np.ndarray] = {}
        start = 0
        for key, shape in MATRIX_SHAPES.items():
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


CALIB_ARRAY_SIZE = sum(a * b for a, b in MATRIX_SHAPES.values())
