"""3D boxes: the one module that owns box conventions and converts between them.

Shape glossary: N boxes, M points.

* **Camera boxes** (the pipeline's convention, KITTI labels): (N, 7) float ``(h, w, l, x, y, z, ry)``
  in the rect camera frame, metres / radians. ``(x, y, z)`` is the *bottom* centre (y points down,
  so the box spans ``y - h .. y``); ``l`` runs along the heading, ``w`` across it, ``h`` vertical;
  ``ry`` rotates about the camera y axis, 0 = heading along +x, positive turns +x towards -z
  (KITTI: ``ry = -pi/2`` faces away from the camera along +z).
* **LiDAR boxes**: (N, 7) float ``(x, y, z, l, w, h, heading)`` in the velo frame with the *gravity*
  centre, heading about +z (0 = along +x_velo). Used only at export and by LiDAR-convention code.

Corner order of :func:`corners_3d` (object frame seen from above: ``a`` along the heading/l,
``b`` along w)::

            +a (front)
        1 ------- 0          bottom face 0..3 at y = y_bottom
        |    ^    |          top face 4..7 at y = y_bottom - h, corner 4 above 0, 5 above 1, ...
        |    |    |          0 = (+l/2, +w/2)   1 = (+l/2, -w/2)
        2 ------- 3          2 = (-l/2, -w/2)   3 = (-l/2, +w/2)
       -b         +b

Object-frame ``(a, b)`` maps to the rect frame by ``x = a cos(ry) + b sin(ry)``,
``z = -a sin(ry) + b cos(ry)`` (the KITTI devkit's rotation about y).
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import rect_to_image, rect_to_velo, velo_to_rect

BOX_FIELDS = ("h", "w", "l", "x", "y", "z", "ry")
LIDAR_BOX_FIELDS = ("x", "y", "z", "l", "w", "h", "heading")

# (a, b) object-frame offsets of the 4 BEV corners, in units of (l/2, w/2); see the module diagram.
_BEV_SIGNS = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64)


def check_boxes(boxes: np.ndarray, name: str = "boxes") -> np.ndarray:
    """Return ``boxes`` as (N, 7) float64 camera boxes, raising ValueError on a wrong shape or bad size."""
    b = np.asarray(boxes, dtype=np.float64)
    if b.ndim == 1 and b.size == 0:
        b = b.reshape(0, 7)
    if b.ndim != 2 or b.shape[1] != 7:
        raise ValueError(f"{name} must have shape (N, 7) (h, w, l, x, y, z, ry), got {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError(f"{name} has non-finite values")
    if np.any(b[:, :3] < 0):
        raise ValueError(f"{name} has negative dimensions")
    return b


def rotation_y(ry: np.ndarray) -> np.ndarray:
    """(N,) angles (rad) -> (N, 3, 3) rotations about the camera y axis (object frame -> rect frame)."""
    c, s = np.cos(ry), np.sin(ry)
    zeros, ones = np.zeros_like(ry), np.ones_like(ry)
    return np.stack(
        [np.stack([c, zeros, s], -1), np.stack([zeros, ones, zeros], -1), np.stack([-s, zeros, c], -1)], -2
    )


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) camera boxes -> (N, 4, 2) BEV corners ``(x, z)`` in metres, rect frame, order of the diagram.

    The winding depends on the sign convention of the plot; code using these polygons must not
    assume one.
    """
    b = check_boxes(boxes)
    a = _BEV_SIGNS[None, :, 0] * b[:, None, 2] / 2  # along l
    c = _BEV_SIGNS[None, :, 1] * b[:, None, 1] / 2  # along w
    cos, sin = np.cos(b[:, 6])[:, None], np.sin(b[:, 6])[:, None]
    x = b[:, None, 3] + a * cos + c * sin
    z = b[:, None, 5] - a * sin + c * cos
    return np.stack([x, z], axis=-1)


def corners_3d(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) camera boxes -> (N, 8, 3) corners in the rect frame, metres (order: module diagram)."""
    b = check_boxes(boxes)
    bev = bev_corners(b)
    y_bottom = np.repeat(b[:, None, 4], 4, axis=1)
    y_top = y_bottom - b[:, None, 0]
    bottom = np.stack([bev[..., 0], y_bottom, bev[..., 1]], axis=-1)
    top = np.stack([bev[..., 0], y_top, bev[..., 1]], axis=-1)
    return np.concatenate([bottom, top], axis=1)


def image_boxes(boxes: np.ndarray, calib: Calibration, image_shape: tuple[int, int]) -> np.ndarray:
    """(N, 7) camera boxes -> (N, 4) float32 2D boxes ``(left, top, right, bottom)`` in pixels of the
    left image (P2): the extent of the 8 projected corners, clipped to ``[0, W - 1] x [0, H - 1]``
    (``image_shape`` = (H, W)). Corners behind the camera are projected at depth 0.1 m. A box wholly
    outside the image clips to zero width or height (:func:`inside_image` is False for it).
    """
    b = check_boxes(boxes)
    if len(b) == 0:
        return np.zeros((0, 4), np.float32)
    corners = corners_3d(b).reshape(-1, 3)
    corners[:, 2] = np.maximum(corners[:, 2], 0.1)
    uv, _ = rect_to_image(corners, calib.P2)
    uv = uv.reshape(len(b), 8, 2)
    h, w = image_shape
    lo = np.clip(uv.min(axis=1), 0, [w - 1, h - 1])
    hi = np.clip(uv.max(axis=1), 0, [w - 1, h - 1])
    return np.column_stack([lo, hi]).astype(np.float32)


def inside_image(bbox: np.ndarray) -> np.ndarray:
    """(N, 4) clipped 2D boxes of :func:`image_boxes` -> (N,) bool: positive width and height."""
    b = np.asarray(bbox, np.float64).reshape(-1, 4)
    return (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])


def points_to_box_frame(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(M, 3) rect-frame points -> (N, M, 3) coordinates ``(a, dy, b)`` in each box's object frame.

    ``a`` along l, ``b`` along w (metres from the bottom centre), ``dy`` = y - y_bottom (<= 0 inside).
    """
    b = check_boxes(boxes)
    p = np.asarray(points, dtype=np.float64)[:, :3]
    d = p[None, :, :] - b[:, None, 3:6]
    cos, sin = np.cos(b[:, 6])[:, None], np.sin(b[:, 6])[:, None]
    a = d[..., 0] * cos - d[..., 2] * sin
    c = d[..., 0] * sin + d[..., 2] * cos
    return np.stack([a, d[..., 1], c], axis=-1)


def points_in_boxes(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(M, 3) rect-frame points, (N, 7) camera boxes -> (M, N) bool, True where the point is inside.

    Inside means ``|a| <= l/2``, ``|b| <= w/2`` and ``y_bottom - h <= y <= y_bottom`` (closed box).
    """
    b = check_boxes(boxes)
    local = points_to_box_frame(points, b)
    inside = (
        (np.abs(local[..., 0]) <= b[:, None, 2] / 2)
        & (np.abs(local[..., 2]) <= b[:, None, 1] / 2)
        & (local[..., 1] <= 0)
        & (local[..., 1] >= -b[:, None, 0])
    )
    return inside.T


def alpha_from_ry(ry: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """KITTI observation angle: ``alpha = ry - atan2(x, z)`` wrapped to [-pi, pi) (rad).

    ``x``, ``z``: box location in the rect frame (metres); ``atan2(x, z)`` is the ray azimuth.
    """
    return wrap_angle(np.asarray(ry) - np.arctan2(x, z))


def ry_from_alpha(alpha: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Inverse of :func:`alpha_from_ry`, wrapped to [-pi, pi)."""
    return wrap_angle(np.asarray(alpha) + np.arctan2(x, z))


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def camera_to_lidar_boxes(boxes: np.ndarray, calib: Calibration) -> np.ndarray:
    """(N, 7) camera boxes -> (N, 7) LiDAR boxes ``(x, y, z, l, w, h, heading)``, velo frame, gravity centre.

    The heading is exact for KITTI's near-identity R0_rect and Tr rotation: ``heading = -ry - pi/2``.
    """
    b = check_boxes(boxes)
    centre = b[:, 3:6].copy()
    centre[:, 1] -= b[:, 0] / 2  # bottom centre -> gravity centre (y down)
    centre_velo = rect_to_velo(centre, calib) if len(b) else np.zeros((0, 3))
    heading = wrap_angle(-b[:, 6] - np.pi / 2)
    return np.column_stack([centre_velo, b[:, 2], b[:, 1], b[:, 0], heading])


def lidar_to_camera_boxes(boxes_lidar: np.ndarray, calib: Calibration) -> np.ndarray:
    """Inverse of :func:`camera_to_lidar_boxes`: (N, 7) LiDAR boxes -> (N, 7) camera boxes."""
    bl = np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7)
    centre = velo_to_rect(bl[:, :3], calib) if len(bl) else np.zeros((0, 3))
    centre[:, 1] += bl[:, 5] / 2
    ry = wrap_angle(-bl[:, 6] - np.pi / 2)
    return np.column_stack([bl[:, 5], bl[:, 4], bl[:, 3], centre, ry])
