"""Coordinate frames of the KITTI rig and the transforms between them.

Frames (all metres):

* **velo** -- Velodyne HDL-64E frame: x forward, y left, z up.
* **cam0** -- unrectified reference camera frame (camera 0).
* **rect** -- rectified camera frame, the pipeline's canonical 3D frame: x right, y down, z forward.
  ``x_rect = R0_rect @ Tr_velo_to_cam @ [x_velo; 1]``.
* **image** -- pixel coordinates (u right, v down) of the rectified left colour camera (camera 2),
  ``[u*z', v*z', z'] = P2 @ [x_rect; 1]``.

KITTI's P2 = K @ [I | t2] has a non-zero translation (camera 2 sits about 6 cm left of camera 0),
so ``z' = z + P2[2,3]`` and the inverse projection subtracts ``P2[0,3]`` and ``P2[1,3]``. The
stereo baseline and focal length always come from P2 and P3, never from a constant.

Functions written with plain arithmetic (:func:`image_to_rect`, :func:`disparity_to_depth`,
:func:`depth_to_disparity`) work unchanged on numpy arrays and torch tensors of any shape.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.geometry.calibration import Calibration

ArrayLike = Any  # np.ndarray or torch.Tensor: the arithmetic-only functions accept either


def _to_4x4(m: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[: m.shape[0], : m.shape[1]] = m
    return out


def velo_to_rect_matrix(calib: Calibration) -> np.ndarray:
    """(4, 4) homogeneous transform velo -> rect: ``R0_rect @ Tr_velo_to_cam``."""
    return _to_4x4(calib.R0_rect) @ _to_4x4(calib.Tr_velo_to_cam)


def _check_points(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"{name} must have shape (N, 3+), got {points.shape}")
    return points


def velo_to_rect(points_velo: np.ndarray, calib: Calibration) -> np.ndarray:
    """(N, 3+) points in the velo frame (metres) -> (N, 3) float64 points in the rect frame (metres).

    Extra columns (intensity) are ignored.
    """
    p = _check_points(points_velo, "points_velo")[:, :3].astype(np.float64)
    t = velo_to_rect_matrix(calib)
    return p @ t[:3, :3].T + t[:3, 3]


def rect_to_velo(points_rect: np.ndarray, calib: Calibration) -> np.ndarray:
    """(N, 3) points in the rect frame (metres) -> (N, 3) float64 points in the velo frame (metres)."""
    p = _check_points(points_rect, "points_rect")[:, :3].astype(np.float64)
    t = np.linalg.inv(velo_to_rect_matrix(calib))
    return p @ t[:3, :3].T + t[:3, 3]


def rect_to_image(points_rect: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) rect-frame points (metres) with a (3, 4) projection matrix.

    Returns ``uv`` (N, 2) float64 pixels and ``depth`` (N,) float64 metres, the third homogeneous
    coordinate (``z + P[2, 3]``; KITTI's P[2, 3] is ~0 so this is the rect z). Points with depth <= 0
    get uv = nan.
    """
    p = _check_points(points_rect, "points_rect")[:, :3].astype(np.float64)
    h = p @ P[:, :3].T + P[:, 3]
    depth = h[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[:, :2] / depth[:, None]
    uv[depth <= 0] = np.nan
    return uv, depth


def image_to_rect(u: ArrayLike, v: ArrayLike, depth: ArrayLike, P: np.ndarray) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """Back-project pixels ``(u, v)`` at ``depth`` (metres) to the rect frame; inverse of rect_to_image.

    ``u``, ``v``, ``depth``: arrays/tensors of one broadcastable shape (pixels, pixels, metres).
    Returns ``(x, y, z)`` of that shape, rect frame, metres. With ``f_u = P[0,0]``, ``c_u = P[0,2]``:
    ``z = depth - P[2,3]``, ``x = ((u - c_u) * depth - P[0,3]) / f_u``, and likewise y. This is the
    paper's Eq. 2 plus the small translation of P2 that Pseudo-LiDAR ignores.
    """
    fu, fv, cu, cv = float(P[0, 0]), float(P[1, 1]), float(P[0, 2]), float(P[1, 2])
    # The full inverse of [fu 0 cu tx; 0 fv cv ty; 0 0 1 tz]: z_h = z + tz, u*z_h = fu x + cu z + tx.
    tx, ty, tz = float(P[0, 3]), float(P[1, 3]), float(P[2, 3])
    z = depth - tz
    x = ((u - cu) * depth - tx + cu * tz) / fu
    y = ((v - cv) * depth - ty + cv * tz) / fv
    return x, y, z


def focal_length(calib: Calibration) -> tuple[float, float]:
    """``(f_u, f_v)`` of the left colour camera, pixels (from P2)."""
    return float(calib.P2[0, 0]), float(calib.P2[1, 1])


def principal_point(calib: Calibration) -> tuple[float, float]:
    """``(c_u, c_v)`` of the left colour camera, pixels (from P2)."""
    return float(calib.P2[0, 2]), float(calib.P2[1, 2])


def stereo_baseline(calib: Calibration) -> float:
    """Baseline between the rectified colour cameras 2 and 3, metres: ``(P2[0,3] - P3[0,3]) / f_u``.

    ``P_i[0,3] = f_u * t_x,i`` where ``t_x,i`` is the x offset of camera i; for KITTI this is about
    0.54 m. Raises if the two cameras share a focal length that differs, or the baseline is not
    positive (cameras swapped or not a rectified pair).
    """
    fu2, fu3 = calib.P2[0, 0], calib.P3[0, 0]
    if not np.isclose(fu2, fu3, rtol=1e-6):
        raise ValueError(f"P2 and P3 focal lengths differ ({fu2} vs {fu3}): not a rectified pair")
    b = float((calib.P2[0, 3] - calib.P3[0, 3]) / fu2)
    if b <= 0:
        raise ValueError(f"stereo baseline from P2/P3 is {b:.4f} m; expected a positive baseline")
    return b


def disparity_to_depth(disparity: ArrayLike, focal_u: float, baseline: float) -> ArrayLike:
    """Depth (metres) from disparity (pixels): ``f_u * b / d``; 0 where the disparity is <= 0 (invalid).

    Works on numpy arrays and torch tensors of any shape; dtype follows the input.
    """
    d = disparity
    valid = d > 0
    safe = d * valid + ~valid  # 1 where invalid; adding a bool keeps the dtype
    return (focal_u * baseline / safe) * valid


def depth_to_disparity(depth: ArrayLike, focal_u: float, baseline: float) -> ArrayLike:
    """Disparity (pixels) from depth (metres): ``f_u * b / z``; 0 where the depth is <= 0 (invalid).

    The same formula as :func:`disparity_to_depth` (it is its own inverse); a separate name keeps call
    sites readable.
    """
    return disparity_to_depth(depth, focal_u, baseline)


def depth_map_to_points(depth: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a (H, W) depth map (metres, 0 = invalid) to rect-frame points.

    Returns ``points`` (M, 3) float32 rect frame metres, one per valid pixel in row-major order, and
    ``pixels`` (M, 2) int64 ``(v, u)`` indices of those pixels.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {depth.shape}")
    v, u = np.nonzero(depth > 0)
    z = depth[v, u].astype(np.float64)
    x, y, zr = image_to_rect(u.astype(np.float64), v.astype(np.float64), z, P)
    pts = np.stack([x, y, zr], axis=1).astype(np.float32)
    return pts, np.stack([v, u], axis=1)
