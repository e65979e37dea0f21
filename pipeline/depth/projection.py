"""Sparse depth maps from LiDAR points: project into the image and keep the nearest point per pixel.

A point at pixel ``(u, v)`` (u right, v down, continuous, pixel centres at integers) lands in the pixel
``(round(v), round(u))`` with halves rounded up (``floor(x + 0.5)``); points at or behind
``min_depth`` and points that land outside the image are dropped. Several points in one pixel -- the
LiDAR sits behind and above the camera, so it sees surfaces the camera cannot -- resolve to the nearest
one (a z-buffer), never to whichever was written last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.frames import rect_to_image

#: Points at or nearer than this (metres, homogeneous depth) are dropped ("z <= 0.1 m").
MIN_DEPTH = 0.1


@dataclass(frozen=True)
class ProjectionCounts:
    """What happened to the points of one projection: every input point is in exactly one count."""

    n_points: int
    kept: int  # the nearest point of its pixel: written to the map
    not_in_front: int  # depth <= min_depth: behind the camera (half of a 360-degree scan) or closer than min_depth
    outside: int  # in front of the camera but outside the image
    occluded: int  # in the image but behind a nearer point of the same pixel


def _check_inputs(points_rect: np.ndarray, P: np.ndarray, image_shape: tuple[int, int]) -> np.ndarray:
    pts = np.asarray(points_rect)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"points_rect must have shape (M, 3+), got {pts.shape}")
    n_bad = int(np.count_nonzero(~np.isfinite(pts[:, :3]).all(axis=1)))
    if n_bad:
        raise ValueError(f"points_rect has {n_bad} points with non-finite coordinates")
    if np.asarray(P).shape != (3, 4):
        raise ValueError(f"P must be a (3, 4) projection matrix, got shape {np.asarray(P).shape}")
    h, w = image_shape
    if int(h) != h or int(w) != w or h <= 0 or w <= 0:
        raise ValueError(f"image_shape must be two positive integers (H, W), got {image_shape}")
    return pts


def _check_min_depth(min_depth: float) -> None:
    if not (np.isfinite(min_depth) and min_depth >= 0):
        raise ValueError(f"min_depth must be a finite number >= 0 m, got {min_depth!r}")


def project_points(
    points_rect: np.ndarray, P: np.ndarray, image_shape: tuple[int, int], min_depth: float = MIN_DEPTH
) -> tuple[np.ndarray, ProjectionCounts]:
    """Project (M, 3+) rect-frame points (metres) into a (H, W) float32 sparse depth map (metres, 0 = empty).

    ``P``: the (3, 4) projection matrix of the image (P2 for the left colour image); depth is the
    homogeneous depth ``z + P[2, 3]`` of :func:`pipeline.geometry.frames.rect_to_image`. Columns after
    the third (intensity) are ignored. Returns the map and the :class:`ProjectionCounts`.
    """
    pts = _check_inputs(points_rect, P, image_shape)
    _check_min_depth(min_depth)
    h, w = int(image_shape[0]), int(image_shape[1])
    depth_map = np.zeros((h, w), dtype=np.float32)
    n = pts.shape[0]
    if n == 0:
        return depth_map, ProjectionCounts(0, 0, 0, 0, 0)
    uv, depth = rect_to_image(pts, np.asarray(P, dtype=np.float64))
    in_front = depth > min_depth
    uv, depth = uv[in_front], depth[in_front]
    col = np.floor(uv[:, 0] + 0.5).astype(np.int64)
    row = np.floor(uv[:, 1] + 0.5).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    pixel, depth = row[inside] * w + col[inside], depth[inside]
    # Sort by pixel, then by depth within a pixel: the first entry of each pixel's run is the nearest.
    order = np.lexsort((depth, pixel))
    pixel, depth = pixel[order], depth[order]
    first = np.ones(pixel.size, dtype=bool)
    first[1:] = pixel[1:] != pixel[:-1]
    depth_map.ravel()[pixel[first]] = depth[first]
    kept = int(np.count_nonzero(first))
    counts = ProjectionCounts(
        n_points=n,
        kept=kept,
        not_in_front=int(n - np.count_nonzero(in_front)),
        outside=int(np.count_nonzero(~inside)),
        occluded=int(pixel.size - kept),
    )
    return depth_map, counts


def project_to_depth_map(
    points_rect: np.ndarray, P: np.ndarray, image_shape: tuple[int, int], min_depth: float = MIN_DEPTH
) -> np.ndarray:
    """(H, W) float32 sparse depth map (metres, 0 = empty) of (M, 3+) rect-frame points (metres).

    The nearest point wins in each pixel; see :func:`project_points`, which also returns the counts of
    dropped points.
    """
    return project_points(points_rect, P, image_shape, min_depth)[0]
