"""numba kernels of the cloud stage: Eq. 1 back-projection fused with the area scope and the point
classes, and the ground-point selection. :func:`pipeline.geometry.points.disparity_to_points` is the
numpy reference of the back-projection (tested equal).

Point classes: ``FG`` (a pixel of the group's classes), ``BG`` (any other pixel), ``FIT`` (a
background pixel of the road region whose point lies near the nominal plane: a RANSAC candidate).
"""

from __future__ import annotations

import numpy as np
from numba import njit

FG, BG, FIT = 0, 1, 2


@njit(cache=True)
def stereo_points(disparity: np.ndarray, confidence: np.ndarray, instance: np.ndarray, fg_lookup: np.ndarray,
                  road: np.ndarray, top_row: int, P: np.ndarray, baseline: float, min_disparity: float,
                  max_depth: float, scope: np.ndarray, nominal: np.ndarray, band: float,
                  fit_max_depth: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Points of one frame: ``(values (M, 4) float32 x, y, z rect m + confidence, classes (M,) uint8)``.

    ``disparity``, ``confidence`` (H, W) float32; ``instance`` (H, W) uint16 test-time mask ids;
    ``fg_lookup`` (K + 1,) bool, True for the ids of the group's classes; the road region is ``road``
    (H, W) bool when it is that size, else the pixels of no instance at rows ``>= top_row``; ``P`` (3, 4)
    P2; ``scope`` (6,) x/y/z min/max (rect, m); ``nominal`` (4,) the nominal ground plane; a region point
    is a RANSAC candidate (``FIT``) when within ``band`` m of it and at most ``fit_max_depth`` deep.
    Row-major pixel order.
    """
    h, w = disparity.shape
    has_road = road.shape[0] == h and road.shape[1] == w
    fu, fv, cu, cv = P[0, 0], P[1, 1], P[0, 2], P[1, 2]
    tx, ty, tz = P[0, 3], P[1, 3], P[2, 3]
    out = np.empty((h * w, 4), np.float32)
    cls = np.empty(h * w, np.uint8)
    n = 0
    for v in range(h):
        for u in range(w):
            d = disparity[v, u]
            if not d >= min_disparity:  # also drops NaN
                continue
            depth = fu * baseline / d
            if depth > max_depth:
                continue
            z = depth - tz
            x = ((u - cu) * depth - tx + cu * tz) / fu
            y = ((v - cv) * depth - ty + cv * tz) / fv
            if x < scope[0] or x > scope[1] or y < scope[2] or y > scope[3] or z < scope[4] or z > scope[5]:
                continue
            c = min(max(confidence[v, u], 0.0), 1.0)
            out[n, 0], out[n, 1], out[n, 2], out[n, 3] = x, y, z, c
            k = instance[v, u]
            if fg_lookup[k]:
                cls[n] = FG
            else:
                in_region = road[v, u] if has_road else (k == 0 and v >= top_row)
                if in_region and z <= fit_max_depth and \
                        abs(nominal[0] * x + nominal[1] * y + nominal[2] * z + nominal[3]) <= band:
                    cls[n] = FIT
                else:
                    cls[n] = BG
            n += 1
    return out[:n], cls[:n]


@njit(cache=True)
def select_points(values: np.ndarray, cls: np.ndarray, plane: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Keep foreground points and background points within ``tau`` m of ``plane`` (unit normal).

    Compacts ``values`` and ``cls`` **in place** (no copy of a frame's points) and returns views
    ``(values[:K] (K, 4) float32, kind[:K] (K,) uint8 0 = foreground, 1 = ground)``, input order kept.
    """
    k = 0
    for i in range(values.shape[0]):
        if cls[i] == FG:
            kind = 0
        else:
            dist = plane[0] * values[i, 0] + plane[1] * values[i, 1] + plane[2] * values[i, 2] + plane[3]
            if abs(dist) > tau:
                continue
            kind = 1
        if k != i:
            values[k, 0], values[k, 1], values[k, 2], values[k, 3] = values[i, 0], values[i, 1], values[i, 2], values[i, 3]
        cls[k] = kind
        k += 1
    return values[:k], cls[:k]


@njit(cache=True)
def gather_fit(values: np.ndarray, cls: np.ndarray, max_points: int) -> tuple[np.ndarray, int]:
    """``(points (K, 3) float32, count)``: the ``FIT`` points, evenly subsampled to at most ``max_points``
    (every ``count / max_points``-th one, in input order), and how many there were."""
    count = 0
    for i in range(cls.shape[0]):
        if cls[i] == FIT:
            count += 1
    k = min(count, max_points)
    out = np.empty((k, 3), np.float32)
    if k == 0:
        return out, count
    step = count / k
    j = 0  # index among FIT points
    taken = 0
    for i in range(cls.shape[0]):
        if cls[i] != FIT:
            continue
        if taken < k and j >= int(taken * step):
            out[taken, 0], out[taken, 1], out[taken, 2] = values[i, 0], values[i, 1], values[i, 2]
            taken += 1
        j += 1
    return out, count
