"""Disparity -> pseudo-LiDAR points by the paper's Eq. 1, with each frame's own calibration.

CG-Stereo (Li, Ku, Waslander 2020), Eq. 1::

    z = f_u * b / d,    x = (u - c_u) * z / f_u,    y = (v - c_v) * z / f_v

with ``f_u, f_v, c_u, c_v`` from P2 and the baseline ``b`` from P2/P3
(:func:`pipeline.geometry.frames.stereo_baseline`). The back-projection also removes P2's small
translation (camera 2 sits about 6 cm from camera 0), exactly as
:func:`pipeline.geometry.frames.image_to_rect` does, so points are in the rect frame of camera 0 like
the labels and the LiDAR.

This module holds the plain numpy reference; :mod:`pipeline.clouds.kernels` fuses the same arithmetic
with the filtering in one numba pass and is tested against it.
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.frames import image_to_rect


def disparity_to_points(disparity: np.ndarray, P2: np.ndarray, baseline: float, min_disparity: float,
                        max_depth: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Back-project a disparity map to rect-frame points.

    ``disparity`` (H, W) float pixels (0 = invalid); ``P2`` (3, 4) left colour camera projection;
    ``baseline`` metres. Pixels with ``disparity < min_disparity`` (and ``<= 0``) or whose depth
    ``f_u b / d`` exceeds ``max_depth`` metres are dropped, so there is no division by zero and no
    point at infinity.

    Returns ``points`` (M, 3) float32 rect frame, metres, in row-major pixel order, and ``pixels``
    (M,) int64 flat indices ``v * W + u`` of the kept pixels.
    """
    disparity = np.asarray(disparity)
    if disparity.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got {disparity.shape}")
    if not min_disparity > 0:
        raise ValueError(f"min_disparity must be > 0, got {min_disparity}")
    fu = float(P2[0, 0])
    d = disparity.astype(np.float64).ravel()
    with np.errstate(divide="ignore"):
        depth = np.where(d >= min_disparity, fu * baseline / np.maximum(d, min_disparity), np.inf)
    keep = np.flatnonzero(depth <= max_depth)
    w = disparity.shape[1]
    v, u = np.divmod(keep, w)
    x, y, z = image_to_rect(u.astype(np.float64), v.astype(np.float64), depth[keep], P2)
    return np.stack([x, y, z], axis=1).astype(np.float32), keep.astype(np.int64)


def in_scope(points: np.ndarray, x_range: tuple[float, float], y_range: tuple[float, float],
             z_range: tuple[float, float]) -> np.ndarray:  # fmt: skip
    """(M,) bool: points (M, 3+) (rect frame, metres) inside the closed box ``x_range`` x ``y_range`` x ``z_range``.

    PointRCNN's area scope on KITTI is x in [-40, 40], y in [-1, 3], z in [0, 70.4] m.
    """
    p = np.asarray(points)
    return ((p[:, 0] >= x_range[0]) & (p[:, 0] <= x_range[1]) & (p[:, 1] >= y_range[0]) & (p[:, 1] <= y_range[1])
            & (p[:, 2] >= z_range[0]) & (p[:, 2] <= z_range[1]))  # fmt: skip
