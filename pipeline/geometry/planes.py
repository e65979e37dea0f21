"""Ground planes in the rect frame: ``a x + b y + c z + d = 0`` with a unit normal pointing up (``b < 0``).

The convention is that of KITTI ``planes/`` files (:mod:`pipeline.kitti.planes`): y points down, so
the up normal has ``b < 0`` and ``d`` is the camera's height above the plane (metres). A flat road
under a camera at height ``h`` is ``(0, -1, 0, h)``.

:func:`ransac_plane` fits a plane to stereo points as 3DOP does (Chen et al., NIPS 2015): RANSAC on
the points of the road region, then a least-squares refit on the inliers. The random triples come
from a seeded generator, so a fit is reproducible. :func:`ransac_plane_reference` is the plain numpy
version the numba kernel is tested against.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def nominal_plane(camera_height: float) -> np.ndarray:
    """(4,) float64 level plane ``(0, -1, 0, h)`` at ``camera_height`` metres below the camera (rect frame)."""
    return np.array([0.0, -1.0, 0.0, float(camera_height)])


def normalize_plane(plane: np.ndarray) -> np.ndarray:
    """(4,) float64: ``plane`` scaled to a unit normal pointing up (``b <= 0``). Raises on a zero normal."""
    p = np.asarray(plane, dtype=np.float64).ravel()
    if p.size != 4:
        raise ValueError(f"plane must have 4 coefficients, got {p.size}")
    n = float(np.linalg.norm(p[:3]))
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"plane {p} has a zero or non-finite normal")
    p = p / n
    return -p if p[1] > 0 else p


def plane_distance(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """(M,) float64 signed distance (metres) of (M, 3+) rect-frame points to a unit-normal ``plane``;
    positive above the plane (on the camera's side for a camera above the road)."""
    p = np.asarray(points, dtype=np.float64)[:, :3]
    return p @ plane[:3] + plane[3]


def fit_plane_lsq(points: np.ndarray) -> np.ndarray:
    """(4,) least-squares (total, orthogonal) plane through (M >= 3, 3) points, unit normal up."""
    p = np.asarray(points, dtype=np.float64)[:, :3]
    if len(p) < 3:
        raise ValueError(f"a plane needs at least 3 points, got {len(p)}")
    centre = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - centre, full_matrices=False)
    normal = vt[-1]
    return normalize_plane(np.array([*normal, -float(normal @ centre)]))


def plane_angle_deg(p: np.ndarray, q: np.ndarray) -> float:
    """Angle between the normals of two planes, degrees in [0, 90]."""
    a, b = normalize_plane(p), normalize_plane(q)
    return float(np.degrees(np.arccos(min(abs(float(a[:3] @ b[:3])), 1.0))))


def plane_height_error(p: np.ndarray, q: np.ndarray) -> float:
    """``|d_p - d_q|``: difference of the camera heights above two unit-normal planes, metres."""
    return abs(float(normalize_plane(p)[3] - normalize_plane(q)[3]))


@njit(cache=True)
def _xorshift(state: np.ndarray) -> int:
    x = state[0]
    x ^= (x << np.uint64(13)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x ^= x >> np.uint64(7)
    x ^= (x << np.uint64(17)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    state[0] = x
    return int(x >> np.uint64(11))


@njit(cache=True)
def _ransac(points: np.ndarray, threshold: float, iterations: int, seed: int) -> tuple[np.ndarray, int]:
    """Best (4,) plane of ``iterations`` random triples of (M, 3) float32 points and its inlier count."""
    m = points.shape[0]
    best = np.zeros(4)
    best_count = -1
    state = np.array([np.uint64(seed) * np.uint64(2654435761) + np.uint64(88172645463325252)], dtype=np.uint64)
    if m < 3:
        return best, 0
    for _ in range(iterations):
        i = _xorshift(state) % m
        j = _xorshift(state) % m
        k = _xorshift(state) % m
        if i == j or j == k or i == k:
            continue
        ax, ay, az = points[j, 0] - points[i, 0], points[j, 1] - points[i, 1], points[j, 2] - points[i, 2]
        bx, by, bz = points[k, 0] - points[i, 0], points[k, 1] - points[i, 1], points[k, 2] - points[i, 2]
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-9:
            continue
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        d = -(nx * points[i, 0] + ny * points[i, 1] + nz * points[i, 2])
        count = 0
        for r in range(m):
            if abs(nx * points[r, 0] + ny * points[r, 1] + nz * points[r, 2] + d) <= threshold:
                count += 1
        if count > best_count:
            best_count = count
            best[0], best[1], best[2], best[3] = nx, ny, nz, d
    return best, max(best_count, 0)


@njit(cache=True)
def _triples(m: int, iterations: int, seed: int) -> np.ndarray:
    out = np.empty((iterations, 3), np.int64)
    state = np.array([np.uint64(seed) * np.uint64(2654435761) + np.uint64(88172645463325252)], dtype=np.uint64)
    for t in range(iterations):
        out[t, 0] = _xorshift(state) % m
        out[t, 1] = _xorshift(state) % m
        out[t, 2] = _xorshift(state) % m
    return out


def ransac_triples(m: int, iterations: int, seed: int = 0) -> np.ndarray:
    """(iterations, 3) int64: the index triples :func:`ransac_plane` tries on ``m`` points with ``seed``."""
    return _triples(int(m), int(iterations), int(seed))


def ransac_plane(points: np.ndarray, threshold: float, iterations: int, seed: int = 0) -> tuple[np.ndarray, int]:
    """RANSAC plane of (M, 3+) rect-frame points (metres), refitted by least squares on its inliers.

    ``threshold``: inlier distance, metres; ``iterations``: random triples tried. Returns the (4,)
    unit-normal-up plane and its inlier count (0 and a zero plane when fewer than 3 points or no
    triple spans a plane).
    """
    if threshold <= 0 or iterations < 1:
        raise ValueError(f"RANSAC needs threshold > 0 and iterations >= 1, got {threshold}, {iterations}")
    p = np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float32)
    plane, count = _ransac(p, float(threshold), int(iterations), int(seed))
    if count < 3:
        return np.zeros(4), 0
    inliers = np.abs(p.astype(np.float64) @ plane[:3] + plane[3]) <= threshold
    refit = fit_plane_lsq(p[inliers])
    return refit, int((np.abs(plane_distance(p, refit)) <= threshold).sum())


def ransac_plane_reference(points: np.ndarray, threshold: float, triples: np.ndarray) -> tuple[np.ndarray, int]:
    """Plain numpy RANSAC over given (T, 3) index triples: the best plane before refitting and its
    inlier count (the first best wins ties, as in the kernel)."""
    p = np.asarray(points, dtype=np.float64)[:, :3]
    best, best_count = np.zeros(4), -1
    for i, j, k in triples:
        if len({int(i), int(j), int(k)}) < 3:
            continue
        n = np.cross(p[j] - p[i], p[k] - p[i])
        if np.linalg.norm(n) < 1e-9:
            continue
        n = n / np.linalg.norm(n)
        d = -float(n @ p[i])
        count = int((np.abs(p @ n + d) <= threshold).sum())
        if count > best_count:
            best, best_count = np.array([*n, d]), count
    return best, max(best_count, 0)
