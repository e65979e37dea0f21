"""Analytic scene primitives (plane, oriented box, ellipsoid, capped cylinder) and ray intersection.

Every primitive lives in its own *local* frame, mapped to the world (the rect camera frame, metres)
by ``x_world = rot @ x_local + centre``; ``rot`` is orthogonal (its columns are the local axes in
world coordinates; a mirror, det -1, is allowed). ``half`` (3,) gives the local extent:

==========  ======================================================================================
kind        local shape
==========  ======================================================================================
PLANE       the plane ``y_local = 0`` (normal = local y axis); ``half`` unused
BOX         ``|x| <= hx, |y| <= hy, |z| <= hz``
ELLIPSOID   ``(x/hx)^2 + (y/hy)^2 + (z/hz)^2 <= 1``
CYLINDER    axis = local z: ``(x/hx)^2 + (y/hy)^2 <= 1`` and ``|z| <= hz`` (capped)
==========  ======================================================================================

So every bounded primitive lies inside its local box ``[-half, half]``, which the ray caster uses
for its screen-space and angular bounds. Intersections are computed in the local frame
(:func:`hit_local`, numba) with a plain numpy reference (:func:`intersect_reference`) for tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

KIND_PLANE, KIND_BOX, KIND_ELLIPSOID, KIND_CYLINDER = 0, 1, 2, 3

# Material row layout (see textures.py): two colours, pattern, frequency, contrast, lidar reflectivity,
# texture seed and one pattern-specific parameter.
M_C1, M_C2, M_PATTERN, M_FREQ, M_CONTRAST, M_REFLECT, M_SEED, M_PARAM = 0, 3, 6, 7, 8, 9, 10, 11
N_MAT = 12

INF = np.inf


@dataclass
class Primitives:
    """A struct-of-arrays table of P primitives (see the module docstring for frames and kinds).

    ``kind`` (P,) int32; ``rot`` (P, 3, 3) float64 local->world; ``centre`` (P, 3) float64 world
    metres; ``half`` (P, 3) float64 metres; ``obj`` (P,) int32 scene-object id (0 = background);
    ``sem`` (P,) int32 Cityscapes train id; ``mat`` (P, N_MAT) float64 material row.
    """

    kind: np.ndarray
    rot: np.ndarray
    centre: np.ndarray
    half: np.ndarray
    obj: np.ndarray
    sem: np.ndarray
    mat: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    def corners(self) -> np.ndarray:
        """(P, 8, 3) world corners of each primitive's local box ``[-half, half]`` (planes: zeros)."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        local = signs[None] * self.half[:, None, :]  # (P, 8, 3)
        return np.einsum("pij,pkj->pki", self.rot, local) + self.centre[:, None, :]


@dataclass
class PrimitiveBuilder:
    """Collects primitives one by one (scene building) and packs them into :class:`Primitives`."""

    rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, int, int, np.ndarray]] = field(
        default_factory=list
    )

    def add(
        self, kind: int, rot: np.ndarray, centre: np.ndarray, half: np.ndarray, obj: int, sem: int,
        mat: np.ndarray,
    ) -> None:
        """Append one primitive (``rot`` (3, 3) local->world, ``centre``/``half`` (3,) metres)."""
        m = np.asarray(mat, np.float64)
        if m.shape != (N_MAT,):
            raise ValueError(f"material row must have {N_MAT} values, got {m.shape}")
        self.rows.append((kind, np.asarray(rot, np.float64), np.asarray(centre, np.float64),
                          np.asarray(half, np.float64), obj, sem, m))  # fmt: skip

    def build(self) -> Primitives:
        if not self.rows:
            raise ValueError("a scene needs at least one primitive")
        k, r, c, h, o, s, m = zip(*self.rows)
        return Primitives(
            kind=np.array(k, np.int32), rot=np.stack(r), centre=np.stack(c), half=np.stack(h),
            obj=np.array(o, np.int32), sem=np.array(s, np.int32), mat=np.stack(m),
        )  # fmt: skip


@njit(cache=True)
def hit_local(
    kind: int, hx: float, hy: float, hz: float, ox: float, oy: float, oz: float, dx: float, dy: float, dz: float,
    tnear: float,
) -> float:  # fmt: skip
    """Smallest ray parameter ``t > tnear`` where ``o + t d`` (local frame) enters the primitive; inf if none.

    ``t`` is in units of ``|d|`` (metres when d is a unit vector). Rays starting inside a bounded
    primitive report no hit (no scene ray starts inside one).
    """
    if kind == 0:  # plane y = 0
        if abs(dy) < 1e-12:
            return INF
        t = -oy / dy
        return t if t > tnear else INF
    if kind == 1:  # slab test
        t0, t1 = -INF, INF
        for o, d, h in ((ox, dx, hx), (oy, dy, hy), (oz, dz, hz)):
            if abs(d) < 1e-12:
                if abs(o) > h:
                    return INF
            else:
                a = (-h - o) / d
                b = (h - o) / d
                if a > b:
                    a, b = b, a
                t0 = max(t0, a)
                t1 = min(t1, b)
                if t0 > t1:
                    return INF
        return t0 if t0 > tnear else INF
    if kind == 2:  # unit sphere after scaling
        px, py, pz = ox / hx, oy / hy, oz / hz
        qx, qy, qz = dx / hx, dy / hy, dz / hz
        a = qx * qx + qy * qy + qz * qz
        b = px * qx + py * qy + pz * qz
        c = px * px + py * py + pz * pz - 1.0
        disc = b * b - a * c
        if disc < 0 or c < 0:
            return INF
        t = (-b - np.sqrt(disc)) / a
        return t if t > tnear else INF
    # capped elliptic cylinder along local z
    best = INF
    px, py = ox / hx, oy / hy
    qx, qy = dx / hx, dy / hy
    a = qx * qx + qy * qy
    c = px * px + py * py - 1.0
    if c < 0 and abs(oz) <= hz:
        return INF
    if a > 1e-18:
        b = px * qx + py * qy
        disc = b * b - a * c
        if disc >= 0:
            t = (-b - np.sqrt(disc)) / a
            if t > tnear and abs(oz + t * dz) <= hz:
                best = t
    if abs(dz) > 1e-12:
        for s in (-1.0, 1.0):
            t = (s * hz - oz) / dz
            if tnear < t < best:
                ux, uy = px + t * qx, py + t * qy
                if ux * ux + uy * uy <= 1.0:
                    best = t
    return best


@njit(cache=True)
def normal_local(
    kind: int, hx: float, hy: float, hz: float, px: float, py: float, pz: float
) -> tuple[float, float, float]:
    """Outward unit normal (local frame) at the surface point ``p`` of a primitive."""
    if kind == 0:
        return 0.0, 1.0, 0.0
    if kind == 1:
        ax, ay, az = abs(px) / hx, abs(py) / hy, abs(pz) / hz
        if ax >= ay and ax >= az:
            return (1.0 if px > 0 else -1.0), 0.0, 0.0
        if ay >= az:
            return 0.0, (1.0 if py > 0 else -1.0), 0.0
        return 0.0, 0.0, (1.0 if pz > 0 else -1.0)
    if kind == 2:
        nx, ny, nz = px / (hx * hx), py / (hy * hy), pz / (hz * hz)
    else:
        side = (px / hx) ** 2 + (py / hy) ** 2
        if abs(pz) >= hz * (1.0 - 1e-9) and side < 1.0 - 1e-6:
            return 0.0, 0.0, (1.0 if pz > 0 else -1.0)
        nx, ny, nz = px / (hx * hx), py / (hy * hy), 0.0
    n = np.sqrt(nx * nx + ny * ny + nz * nz)
    return nx / n, ny / n, nz / n


def intersect_reference(
    prims: Primitives, origins: np.ndarray, dirs: np.ndarray, tnear: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Brute-force numpy ray casting: every ray against every primitive (the reference for tests).

    ``origins`` (N, 3) or (3,) and ``dirs`` (N, 3), world frame. Returns ``t`` (N,) float64 (inf where
    nothing is hit; units of ``|d|``) and the index (N,) int64 of the nearest primitive (-1 = none).
    """
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    o = np.broadcast_to(np.asarray(origins, np.float64), d.shape)
    best = np.full(len(d), np.inf)
    index = np.full(len(d), -1, np.int64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(len(prims)):
            lo = (o - prims.centre[k]) @ prims.rot[k]  # R^T (o - c) for row vectors
            ld = d @ prims.rot[k]
            t = _reference_local(int(prims.kind[k]), prims.half[k], lo, ld, tnear)
            closer = t < best
            best[closer] = t[closer]
            index[closer] = k
    return best, index


def _reference_local(kind: int, h: np.ndarray, o: np.ndarray, d: np.ndarray, tnear: float) -> np.ndarray:
    """Vectorised numpy twin of :func:`hit_local` for (N, 3) local origins/directions."""
    inf = np.full(len(d), np.inf)
    if kind == KIND_PLANE:
        t = -o[:, 1] / d[:, 1]
    elif kind == KIND_BOX:
        a, b = (-h - o) / d, (h - o) / d
        t0 = np.nanmax(np.minimum(a, b), axis=1)
        t1 = np.nanmin(np.maximum(a, b), axis=1)
        outside = np.any((np.abs(d) < 1e-12) & (np.abs(o) > h), axis=1)
        t = np.where((t0 <= t1) & ~outside, t0, np.inf)
    elif kind == KIND_ELLIPSOID:
        p, q = o / h, d / h
        a, b, c = (q * q).sum(1), (p * q).sum(1), (p * p).sum(1) - 1
        disc = b * b - a * c
        t = np.where((disc >= 0) & (c >= 0), (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
    else:
        p, q = o[:, :2] / h[:2], d[:, :2] / h[:2]
        a, b, c = (q * q).sum(1), (p * q).sum(1), (p * p).sum(1) - 1
        disc = b * b - a * c
        ts = (-b - np.sqrt(np.maximum(disc, 0))) / a
        side_ok = (disc >= 0) & (a > 1e-18) & (ts > tnear) & (np.abs(o[:, 2] + ts * d[:, 2]) <= h[2])
        t = np.where(side_ok, ts, np.inf)
        for s in (-1.0, 1.0):
            tc = (s * h[2] - o[:, 2]) / d[:, 2]
            u = p + tc[:, None] * q
            cap_ok = (tc > tnear) & ((u * u).sum(1) <= 1) & (np.abs(d[:, 2]) > 1e-12)
            t = np.where(cap_ok & (tc < t), tc, t)
        t = np.where((c < 0) & (np.abs(o[:, 2]) <= h[2]), np.inf, t)
    t = np.where(np.isfinite(t) & (t > tnear), t, inf)
    return t
