"""Procedural surface textures: colour and LiDAR reflectivity as functions of a 3D surface point.

A texture is evaluated at the hit point in the primitive's local frame (metres), so both cameras
(and the LiDAR) see the same surface pattern and stereo matching is well posed. Patterns are built
from multi-octave value noise; octaves finer than about two pixels at the hit (``footprint``, metres
per pixel across the surface) fade to their mean, which avoids aliasing that would make the two
views disagree (a mip-map in closed form).

Material rows (:data:`~.primitives.N_MAT` floats): colour 1 (RGB in [0, 1]), colour 2, pattern id,
frequency (1/m), contrast, reflectivity (LiDAR, [0, 1]), seed, one pattern parameter.

The ground is a plane textured from its own layout row (:data:`GROUND_FIELDS`): road between two
lateral edges with lane markings, sidewalk strips, terrain beyond; its class per point is returned
with the colour.
"""

from __future__ import annotations

import numpy as np
from numba import njit

PAT_NOISE, PAT_BRICKS, PAT_WINDOWS, PAT_CHECKER, PAT_GROUND = 0, 1, 2, 3, 4

# Layout row of the ground plane (local x = lateral, metres; local z = along the street).
# Driving lanes span [lanes_lo, lanes_hi] (lane boundaries every lane_width, dashed inside, solid at
# both ends when edge_lines); parking strips may widen the road beyond them.
GROUND_FIELDS = (
    "road_left", "road_right", "walk_left", "walk_right", "lane_width", "dash_length", "dash_period",
    "asphalt_r", "asphalt_g", "asphalt_b", "walk_r", "walk_g", "walk_b", "terrain_r", "terrain_g",
    "terrain_b", "seed", "edge_lines", "lanes_lo", "lanes_hi",
)  # fmt: skip
N_GROUND = len(GROUND_FIELDS)
SEM_ROAD, SEM_SIDEWALK, SEM_TERRAIN = 0, 1, 9


@njit(cache=True)
def _hash(ix: int | np.integer, iy: int | np.integer, iz: int | np.integer, seed: int) -> float:
    """Integer lattice hash -> float in [0, 1) (int64 arithmetic wraps, which is intended)."""
    h = ix * 374761393 + iy * 668265263 + iz * 1440662683 + seed * 2654435761
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF) / 16777216.0


@njit(cache=True)
def value_noise(x: float, y: float, z: float, seed: int) -> float:
    """Smooth value noise in [0, 1) with unit lattice spacing (trilinear with smoothstep weights)."""
    fx, fy, fz = np.floor(x), np.floor(y), np.floor(z)
    ix, iy, iz = np.int64(fx), np.int64(fy), np.int64(fz)
    ux, uy, uz = x - fx, y - fy, z - fz
    ux = ux * ux * (3 - 2 * ux)
    uy = uy * uy * (3 - 2 * uy)
    uz = uz * uz * (3 - 2 * uz)
    v = 0.0
    for dz in range(2):
        wz = uz if dz else 1 - uz
        for dy in range(2):
            wy = uy if dy else 1 - uy
            for dx in range(2):
                wx = ux if dx else 1 - ux
                v += wx * wy * wz * _hash(ix + dx, iy + dy, iz + dz, seed)
    return v


@njit(cache=True)
def value_noise_2d(x: float, z: float, seed: int) -> float:
    """Smooth 2D value noise in [0, 1) (the ground and the sky need only two coordinates)."""
    fx, fz = np.floor(x), np.floor(z)
    ix, iz = np.int64(fx), np.int64(fz)
    ux, uz = x - fx, z - fz
    ux = ux * ux * (3 - 2 * ux)
    uz = uz * uz * (3 - 2 * uz)
    a = _hash(ix, 0, iz, seed) * (1 - ux) + _hash(ix + 1, 0, iz, seed) * ux
    b = _hash(ix, 0, iz + 1, seed) * (1 - ux) + _hash(ix + 1, 0, iz + 1, seed) * ux
    return a * (1 - uz) + b * uz


@njit(cache=True)
def fbm_2d(x: float, z: float, freq: float, octaves: int, seed: int, footprint: float) -> float:
    """2D twin of :func:`fbm`."""
    total = 0.0
    norm = 0.0
    amp = 1.0
    f = freq
    for o in range(octaves):
        w = _lod(f, footprint)
        v = value_noise_2d(x * f, z * f, seed + 7919 * o) if w > 0 else 0.5
        total += amp * (w * v + (1 - w) * 0.5)
        norm += amp
        amp *= 0.55
        f *= 2.03
    return total / norm


@njit(cache=True)
def _lod(freq: float, footprint: float) -> float:
    """Weight of a pattern of spatial frequency ``freq`` (1/m): 1 above 4 px per period, 0 below 2."""
    if footprint <= 0:
        return 1.0
    return min(1.0, max(0.0, (1.0 / (freq * footprint) - 2.0) / 2.0))


@njit(cache=True)
def fbm(x: float, y: float, z: float, freq: float, octaves: int, seed: int, footprint: float) -> float:
    """Fractal noise in [0, 1) (mean 0.5): ``octaves`` of value noise from ``freq`` (1/m) upwards."""
    total = 0.0
    norm = 0.0
    amp = 1.0
    f = freq
    for o in range(octaves):
        w = _lod(f, footprint)
        v = value_noise(x * f, y * f, z * f, seed + 7919 * o) if w > 0 else 0.5
        total += amp * (w * v + (1 - w) * 0.5)
        norm += amp
        amp *= 0.62
        f *= 2.03
    return total / norm


@njit(cache=True)
def _mix(m: np.ndarray, t: float) -> tuple[float, float, float]:
    t = min(1.0, max(0.0, t))
    return (m[0] + (m[3] - m[0]) * t, m[1] + (m[4] - m[1]) * t, m[2] + (m[5] - m[2]) * t)


@njit(cache=True)
def material_albedo(m: np.ndarray, x: float, y: float, z: float, footprint: float) -> tuple[float, float, float]:
    """RGB albedo in [0, 1] of material row ``m`` at local point ``(x, y, z)`` (metres)."""
    pattern = int(m[6])
    freq, contrast, seed = m[7], m[8], int(m[10])
    n = fbm(x, y, z, freq, 6, seed, footprint)
    if pattern == 0:  # PAT_NOISE
        return _mix(m, 0.5 + (n - 0.5) * contrast)
    if pattern == 1:  # PAT_BRICKS: courses of height 1/freq, joints offset every other course
        row = np.floor(y * freq)
        u = (x + z) * freq * 0.5 + 0.5 * (row % 2)
        joint = (y * freq - row) < 0.12 or (u - np.floor(u)) < 0.05
        w = _lod(freq * 2, footprint)
        base = 0.5 + (n - 0.5) * contrast
        t = w * (1.0 if joint else base * 0.4) + (1 - w) * (0.16 + 0.84 * base * 0.4)
        return _mix(m, t)
    if pattern == 2:  # PAT_WINDOWS: floors of height 1/freq, bays of width m[11]
        fy = y * freq
        fx = (x + z) / m[11]
        wy, wx = fy - np.floor(fy), fx - np.floor(fx)
        window = 0.25 < wy < 0.8 and 0.2 < wx < 0.8
        w = _lod(freq * 3, footprint)
        base = 0.5 + (n - 0.5) * contrast
        t = w * ((0.75 + 0.25 * base) if window else 0.3 * base) + (1 - w) * (0.3 + 0.2 * base)
        return _mix(m, t)
    # PAT_CHECKER
    parity = (np.floor(x * freq) + np.floor(y * freq) + np.floor(z * freq)) % 2
    w = _lod(freq * 2, footprint)
    t = w * (0.25 + 0.5 * parity) + (1 - w) * 0.5 + (n - 0.5) * contrast
    return _mix(m, t)


@njit(cache=True)
def ground_sample(g: np.ndarray, x: float, z: float, footprint: float) -> tuple[float, float, float, int, float]:
    """Ground layout ``g`` at lateral ``x`` / longitudinal ``z`` (metres, plane frame).

    Returns ``(r, g, b, semantic class, reflectivity)``.
    """
    seed = int(g[16])
    road_l, road_r = g[0], g[1]
    if road_l <= x <= road_r:
        n = fbm_2d(x, z, 2.5, 5, seed, footprint)
        shade = 0.72 + 0.56 * (n - 0.5) * 2.0
        r, gg, b = g[7] * shade, g[8] * shade, g[9] * shade
        reflect = 0.18 + 0.1 * (n - 0.5)
        # Lane markings: dashed between lanes, solid near both edges; they fade out when too thin.
        mark = False
        lo, hi = g[18], g[19]
        k = np.floor((x - lo) / g[4] + 0.5)
        bx = lo + k * g[4]
        if abs(x - bx) < 0.07 and lo - 1e-6 <= bx <= hi + 1e-6:
            if k == 0 or bx >= hi - 1e-6:
                mark = g[17] > 0
            else:
                mark = (z - np.floor(z / g[6]) * g[6]) < g[5]
        if mark:
            w = _lod(1.0 / 0.28, footprint)
            r, gg, b = r + w * (0.85 - r), gg + w * (0.85 - gg), b + w * (0.8 - b)
            reflect += w * 0.45
        return r, gg, b, SEM_ROAD, reflect
    if road_l - g[2] <= x <= road_r + g[3]:
        n = fbm_2d(x, z, 3.0, 4, seed + 11, footprint)
        tiles = (np.floor(x / 0.3) + np.floor(z / 0.3)) % 2
        w = _lod(1.0 / 0.3, footprint)
        shade = 0.8 + 0.35 * (n - 0.5) * 2.0 + w * 0.08 * (tiles - 0.5)
        return g[10] * shade, g[11] * shade, g[12] * shade, SEM_SIDEWALK, 0.28 + 0.1 * (n - 0.5)
    n = fbm_2d(x, z, 1.5, 5, seed + 23, footprint)
    t = 0.5 + (n - 0.5) * 2.5
    t = min(1.0, max(0.0, t))
    r, gg, b = g[13] * (0.6 + 0.8 * t), g[14] * (0.6 + 0.8 * t), g[15] * (0.7 + 0.5 * t)
    return r, gg, b, SEM_TERRAIN, 0.35 + 0.15 * (n - 0.5)
