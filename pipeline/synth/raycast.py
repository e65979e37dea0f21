"""Ray casting of :class:`~.primitives.Primitives` for pinhole cameras and a spinning LiDAR.

Both sensors use the same idea: each primitive is tested only against the rays inside a conservative
bounding rectangle of its local box on the sensor's ray grid (pixels for a camera, beam x azimuth
cells for the LiDAR), with a depth buffer keeping the nearest hit. Planes are tested everywhere.

Camera model (exactly what a KITTI ``P = K [I | t]`` describes): the centre is ``C = -K^-1 P[:, 3]``
and the ray of pixel column ``j``, row ``i`` (pixel *centres* at integer coordinates) has direction
``d = K^-1 (j, i, 1)``, so ``P @ [C + s d; 1] = s (j, i, 1)``: the ray parameter ``s`` is the
projective depth that :func:`pipeline.geometry.frames.rect_to_image` returns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from pipeline.synth.primitives import KIND_PLANE, Primitives, hit_local

# A ray must travel this far (metres / projective depth) before it may hit anything.
T_NEAR = 0.05
_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if (a ^ b).bit_count() == 1])


@dataclass(frozen=True)
class PinholeCamera:
    """A rectified pinhole camera: intrinsics ``fu, fv, cu, cv`` (pixels), centre (3,) world metres,
    image ``width`` x ``height`` pixels. Orientation is the world's (rect frame)."""

    fu: float
    fv: float
    cu: float
    cv: float
    centre: np.ndarray
    width: int
    height: int

    @classmethod
    def from_projection(cls, P: np.ndarray, width: int, height: int) -> PinholeCamera:
        """Camera of a (3, 4) rectified projection matrix ``P = K [I | t]`` (K upper triangular, no skew)."""
        K = np.asarray(P, np.float64)[:, :3]
        if abs(K[0, 1]) > 1e-9 or np.any(np.abs(K[2] - (0, 0, 1)) > 1e-9) or abs(K[1, 0]) > 1e-9:
            raise ValueError("projection matrix is not of the rectified form K [I | t]")
        centre = -np.linalg.solve(K, np.asarray(P, np.float64)[:, 3])
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), centre, width, height)

    def directions(self) -> np.ndarray:
        """(H, W, 3) ray directions ``K^-1 (j, i, 1)`` of all pixel centres (world frame, z = 1)."""
        j, i = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        return np.stack([(j - self.cu) / self.fu, (i - self.cv) / self.fv, np.ones_like(j)], axis=-1)


def screen_rects(
    prims: Primitives, cam: PinholeCamera, extent: tuple[int, int, int, int] | None = None
) -> np.ndarray:
    """(P, 4) int64 pixel rectangles ``(row0, row1, col0, col1)`` (half-open) bounding each primitive.

    The local box of each primitive is clipped against the near plane ``depth >= T_NEAR`` and its
    vertices projected; the rectangle is clipped to ``extent`` = ``(row0, row1, col0, col1)``
    (default: the image). Planes get the whole extent; invisible primitives an empty rectangle.
    """
    r0, r1, c0, c1 = extent if extent is not None else (0, cam.height, 0, cam.width)
    rects = np.zeros((len(prims), 4), np.int64)
    corners = prims.corners() - cam.centre  # (P, 8, 3) relative to the camera centre
    for k in range(len(prims)):
        if prims.kind[k] == KIND_PLANE:
            rects[k] = (r0, r1, c0, c1)
            continue
        pts = _clip_near(corners[k])
        if len(pts) == 0:
            continue
        u = cam.fu * pts[:, 0] / pts[:, 2] + cam.cu
        v = cam.fv * pts[:, 1] / pts[:, 2] + cam.cv
        rects[k] = (
            max(r0, int(np.floor(v.min()))), min(r1, int(np.ceil(v.max())) + 1),
            max(c0, int(np.floor(u.min()))), min(c1, int(np.ceil(u.max())) + 1),
        )  # fmt: skip
    return rects


def _clip_near(corners: np.ndarray) -> np.ndarray:
    """Vertices of the (convex) box with corners (8, 3) cut to ``z >= T_NEAR`` (camera-relative)."""
    z = corners[:, 2]
    keep = [corners[z >= T_NEAR]]
    for a, b in _EDGES:
        za, zb = z[a], z[b]
        if (za - T_NEAR) * (zb - T_NEAR) < 0:
            s = (T_NEAR - za) / (zb - za)
            keep.append((corners[a] + s * (corners[b] - corners[a]))[None])
    return np.concatenate(keep)


def cast_camera(prims: Primitives, cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of every pixel ray: ``t`` (H, W) float64 projective depth (inf = sky) and
    ``index`` (H, W) int32 primitive index (-1 = sky)."""
    t = np.full((cam.height, cam.width), np.inf)
    index = np.full((cam.height, cam.width), -1, np.int32)
    rects = screen_rects(prims, cam)
    _cast_camera_kernel(
        cam.fu, cam.fv, cam.cu, cam.cv, cam.centre, prims.kind, prims.rot, prims.centre, prims.half,
        rects, t, index,
    )  # fmt: skip
    return t, index


@njit(cache=True)
def _local_camera_basis(
    rot: np.ndarray, centre: np.ndarray, k: int, cam_c: np.ndarray, fu: float, fv: float, cu: float, cv: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Local origin and the local images of the pixel-direction basis for primitive k."""
    o = np.empty(3)
    a = np.empty(3)
    b = np.empty(3)
    c = np.empty(3)
    for q in range(3):
        o[q] = (rot[k, 0, q] * (cam_c[0] - centre[k, 0]) + rot[k, 1, q] * (cam_c[1] - centre[k, 1])
                + rot[k, 2, q] * (cam_c[2] - centre[k, 2]))  # fmt: skip
        a[q] = rot[k, 0, q] / fu  # d = a * j + b * i + c
        b[q] = rot[k, 1, q] / fv
        c[q] = -rot[k, 0, q] * cu / fu - rot[k, 1, q] * cv / fv + rot[k, 2, q]
    return o, a, b, c


@njit(cache=True)
def _cast_camera_kernel(
    fu: float, fv: float, cu: float, cv: float, cam_c: np.ndarray, kind: np.ndarray, rot: np.ndarray, centre: np.ndarray, half: np.ndarray, rects: np.ndarray, t_buf: np.ndarray,
    idx_buf: np.ndarray,
) -> None:  # fmt: skip
    for k in range(kind.shape[0]):
        r0, r1, c0, c1 = rects[k, 0], rects[k, 1], rects[k, 2], rects[k, 3]
        if r0 >= r1 or c0 >= c1:
            continue
        o, a, b, c = _local_camera_basis(rot, centre, k, cam_c, fu, fv, cu, cv)
        hx, hy, hz = half[k, 0], half[k, 1], half[k, 2]
        for i in range(r0, r1):
            for j in range(c0, c1):
                dx = a[0] * j + b[0] * i + c[0]
                dy = a[1] * j + b[1] * i + c[1]
                dz = a[2] * j + b[2] * i + c[2]
                t = hit_local(kind[k], hx, hy, hz, o[0], o[1], o[2], dx, dy, dz, 0.05)
                if t < t_buf[i, j]:
                    t_buf[i, j] = t
                    idx_buf[i, j] = k


def silhouettes(
    prims: Primitives, cam: PinholeCamera, object_ids: np.ndarray, margin: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each object rendered alone on a canvas extended by ``margin`` pixels around the image.

    ``object_ids`` (M,) int: scene-object ids (``prims.obj``). Returns ``area_all`` (M,) int64 (pixels
    of the silhouette on the whole canvas), ``area_in`` (M,) int64 (inside the image) and ``bbox_in``
    (M, 4) float64 ``(left, top, right, bottom)`` pixel-centre extents inside the image (-1 if none).
    The truncation of object m is ``1 - area_in / area_all`` (exact up to the canvas margin).
    """
    extent = (-margin, cam.height + margin, -margin, cam.width + margin)
    rects = screen_rects(prims, cam, extent)
    ids = np.asarray(object_ids, np.int64)
    area_all = np.zeros(len(ids), np.int64)
    area_in = np.zeros(len(ids), np.int64)
    bbox = np.full((len(ids), 4), -1.0)
    for m, oid in enumerate(ids):
        parts = np.nonzero(prims.obj == oid)[0]
        if len(parts) == 0:
            continue
        rs = rects[parts]
        rs = rs[(rs[:, 0] < rs[:, 1]) & (rs[:, 2] < rs[:, 3])]
        if len(rs) == 0:
            continue
        box = np.array([rs[:, 0].min(), rs[:, 1].max(), rs[:, 2].min(), rs[:, 3].max()], np.int64)
        out = np.zeros(6, np.int64)
        _silhouette_kernel(
            cam.fu, cam.fv, cam.cu, cam.cv, cam.centre, prims.kind, prims.rot, prims.centre, prims.half,
            parts.astype(np.int64), box, cam.height, cam.width, out,
        )  # fmt: skip
        area_all[m], area_in[m] = out[0], out[1]
        if out[1] > 0:
            bbox[m] = (out[4], out[2], out[5], out[3])
    return area_all, area_in, bbox


@njit(cache=True)
def _silhouette_kernel(
    fu: float, fv: float, cu: float, cv: float, cam_c: np.ndarray, kind: np.ndarray, rot: np.ndarray, centre: np.ndarray, half: np.ndarray, parts: np.ndarray, box: np.ndarray,
    H: int, W: int, out: np.ndarray,
) -> None:  # fmt: skip
    """Any-hit test of the object's parts over ``box``; out = (all, in, top, bottom, left, right)."""
    n = parts.shape[0]
    basis = np.empty((n, 4, 3))
    for p in range(n):
        o, a, b, c = _local_camera_basis(rot, centre, parts[p], cam_c, fu, fv, cu, cv)
        basis[p, 0], basis[p, 1], basis[p, 2], basis[p, 3] = o, a, b, c
    top, bottom, left, right = H, -1, W, -1
    n_all = 0
    n_in = 0
    for i in range(box[0], box[1]):
        for j in range(box[2], box[3]):
            for p in range(n):
                k = parts[p]
                dx = basis[p, 1, 0] * j + basis[p, 2, 0] * i + basis[p, 3, 0]
                dy = basis[p, 1, 1] * j + basis[p, 2, 1] * i + basis[p, 3, 1]
                dz = basis[p, 1, 2] * j + basis[p, 2, 2] * i + basis[p, 3, 2]
                t = hit_local(kind[k], half[k, 0], half[k, 1], half[k, 2], basis[p, 0, 0], basis[p, 0, 1],
                              basis[p, 0, 2], dx, dy, dz, 0.05)  # fmt: skip
                if t < np.inf:
                    n_all += 1
                    if 0 <= i < H and 0 <= j < W:
                        n_in += 1
                        top, bottom = min(top, i), max(bottom, i)
                        left, right = min(left, j), max(right, j)
                    break
    out[0], out[1], out[2], out[3], out[4], out[5] = n_all, n_in, top, bottom, left, right


def cast_rays(prims: Primitives, origin: np.ndarray, dirs: np.ndarray, tiles: np.ndarray) -> tuple[
    np.ndarray, np.ndarray
]:
    """Nearest hits on a grid of rays from one origin (the LiDAR).

    ``origin`` (3,) world metres; ``dirs`` (R, C, 3) unit directions (world); ``tiles`` (T, 5) int64
    rows ``(k, row0, row1, col0, col1)``: primitive k is tested on that half-open block of the grid
    (several tiles per primitive are allowed). Returns ``t`` (R, C) float64 metres (inf = no hit) and
    ``index`` (R, C) int32 (-1 = none).
    """
    t = np.full(dirs.shape[:2], np.inf)
    index = np.full(dirs.shape[:2], -1, np.int32)
    _cast_grid_kernel(np.asarray(origin, np.float64), np.ascontiguousarray(dirs, np.float64), prims.kind,
                      prims.rot, prims.centre, prims.half, tiles, t, index)  # fmt: skip
    return t, index


@njit(cache=True)
def _cast_grid_kernel(
    origin: np.ndarray, dirs: np.ndarray, kind: np.ndarray, rot: np.ndarray, centre: np.ndarray, half: np.ndarray, tiles: np.ndarray, t_buf: np.ndarray, idx_buf: np.ndarray
) -> None:
    for n in range(tiles.shape[0]):
        k, r0, r1, c0, c1 = tiles[n, 0], tiles[n, 1], tiles[n, 2], tiles[n, 3], tiles[n, 4]
        o = np.empty(3)
        for q in range(3):
            o[q] = (rot[k, 0, q] * (origin[0] - centre[k, 0]) + rot[k, 1, q] * (origin[1] - centre[k, 1])
                    + rot[k, 2, q] * (origin[2] - centre[k, 2]))  # fmt: skip
        hx, hy, hz = half[k, 0], half[k, 1], half[k, 2]
        for i in range(r0, r1):
            for j in range(c0, c1):
                wx, wy, wz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
                dx = rot[k, 0, 0] * wx + rot[k, 1, 0] * wy + rot[k, 2, 0] * wz
                dy = rot[k, 0, 1] * wx + rot[k, 1, 1] * wy + rot[k, 2, 1] * wz
                dz = rot[k, 0, 2] * wx + rot[k, 1, 2] * wy + rot[k, 2, 2] * wz
                t = hit_local(kind[k], hx, hy, hz, o[0], o[1], o[2], dx, dy, dz, 0.05)
                if t < t_buf[i, j]:
                    t_buf[i, j] = t
                    idx_buf[i, j] = k
