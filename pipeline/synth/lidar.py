"""A 64-beam spinning LiDAR like KITTI's Velodyne HDL-64E, ray-cast against the scene.

Beam elevations follow the HDL-64E's two laser blocks: 32 beams from +2.0 to -8.33 degrees (about
1/3 degree apart) and 32 from -8.83 to -24.9 degrees (about 1/2 degree apart). Each beam fires at
azimuths ``-fov/2 + j * step`` (velo frame: azimuth 0 = forward, positive to the left), 360 degrees
by default as in KITTI's scans. A return has range noise, random dropout (more on grazing and dark
surfaces), a maximum range, and an intensity in [0, 1] from the surface reflectivity and the angle of
incidence. Points are written in the velo frame (x forward, y left, z up; metres).

The sweep is cast like the camera: each primitive is tested only inside a conservative beam x
azimuth block derived from its local box, seen from the sensor (:func:`angular_tiles`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import velo_to_rect_matrix
from pipeline.synth.primitives import KIND_PLANE, Primitives, normal_local
from pipeline.synth.raycast import cast_rays
from pipeline.synth.textures import PAT_GROUND, ground_sample

BEAM_ELEVATIONS_DEG = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.9, 32)])


@dataclass(frozen=True)
class LidarPose:
    """Sensor pose in the world (rect) frame: ``origin`` (3,) metres, ``rot`` (3, 3) velo -> rect."""

    origin: np.ndarray
    rot: np.ndarray

    @classmethod
    def from_calib(cls, calib: Calibration) -> LidarPose:
        m = velo_to_rect_matrix(calib)
        return cls(origin=m[:3, 3].copy(), rot=m[:3, :3].copy())


@dataclass(frozen=True)
class SweepGrid:
    """Beam elevations (R,) and azimuths (C,) in radians, velo frame; ``step`` rad between azimuths."""

    elevation: np.ndarray
    azimuth: np.ndarray
    step: float

    @classmethod
    def hdl64(cls, step_deg: float, fov_deg: float) -> SweepGrid:
        n = round(fov_deg / step_deg)
        az = np.deg2rad(-fov_deg / 2 + step_deg * np.arange(n))
        return cls(np.deg2rad(BEAM_ELEVATIONS_DEG), az, float(np.deg2rad(step_deg)))

    @property
    def full_circle(self) -> bool:
        return bool(len(self.azimuth) * self.step >= 2 * np.pi - 1e-9)

    def directions(self) -> np.ndarray:
        """(R, C, 3) unit ray directions in the velo frame."""
        ce, se = np.cos(self.elevation)[:, None], np.sin(self.elevation)[:, None]
        ca, sa = np.cos(self.azimuth)[None, :], np.sin(self.azimuth)[None, :]
        out = np.empty((len(self.elevation), len(self.azimuth), 3))
        out[..., 0], out[..., 1], out[..., 2] = ce * ca, ce * sa, se
        return out


def angular_tiles(prims: Primitives, pose: LidarPose, grid: SweepGrid) -> np.ndarray:
    """(T, 5) int64 tiles ``(k, row0, row1, col0, col1)`` covering every ray that may hit primitive k.

    Bounds come from the primitive's local box in the velo frame: the azimuth range of its
    axis-aligned footprint (the whole circle if the sensor is inside it), and elevations from the
    nearest and farthest horizontal distance to that footprint (corner elevations alone are not
    conservative for edges passing close to the sensor).
    """
    n_rows, n_cols = len(grid.elevation), len(grid.azimuth)
    corners = (prims.corners() - pose.origin) @ pose.rot  # (P, 8, 3) velo frame
    tiles: list[tuple[int, int, int, int, int]] = []
    az0, pad = float(grid.azimuth[0]), 1
    for k in range(len(prims)):
        if prims.kind[k] == KIND_PLANE:
            tiles.append((k, 0, n_rows, 0, n_cols))
            continue
        lo, hi = corners[k].min(0), corners[k].max(0)
        gap = np.maximum(np.maximum(lo[:2], -hi[:2]), 0.0)
        rho_min = float(np.hypot(*gap))
        rho_max = float(np.max(np.hypot(corners[k][:, 0], corners[k][:, 1])))
        el_hi = np.arctan2(hi[2], rho_min if hi[2] > 0 else rho_max)
        el_lo = np.arctan2(lo[2], rho_min if lo[2] < 0 else rho_max)
        rows = np.nonzero((grid.elevation >= el_lo - 1e-9) & (grid.elevation <= el_hi + 1e-9))[0]
        if len(rows) == 0:
            continue
        r0, r1 = int(rows.min()), int(rows.max()) + 1
        if rho_min == 0.0:
            tiles.append((k, r0, r1, 0, n_cols))
            continue
        xs, ys = np.array([lo[0], hi[0], hi[0], lo[0]]), np.array([lo[1], lo[1], hi[1], hi[1]])
        phi = np.arctan2(ys, xs)
        rel = (phi - phi[0] + np.pi) % (2 * np.pi) - np.pi
        a_lo, a_hi = phi[0] + rel.min(), phi[0] + rel.max()
        c0 = int(np.floor((a_lo - az0) / grid.step)) - pad
        c1 = int(np.ceil((a_hi - az0) / grid.step)) + 1 + pad
        if grid.full_circle:
            if c1 - c0 >= n_cols:
                tiles.append((k, r0, r1, 0, n_cols))
                continue
            shift = (c0 // n_cols) * n_cols
            c0, c1 = c0 - shift, c1 - shift
            tiles.append((k, r0, r1, c0, min(c1, n_cols)))
            if c1 > n_cols:
                tiles.append((k, r0, r1, 0, c1 - n_cols))
        else:
            c0, c1 = max(c0, 0), min(c1, n_cols)
            if c0 < c1:
                tiles.append((k, r0, r1, c0, c1))
    return np.array(tiles, np.int64).reshape(-1, 5)


@dataclass
class Scan:
    """A LiDAR sweep: ``points`` (N, 4) float32 ``(x, y, z, intensity)`` velo frame, ``instance`` (N,)
    int32 scene-object id of each return (0 = background)."""

    points: np.ndarray
    instance: np.ndarray


def scan(
    prims: Primitives, ground: np.ndarray, pose: LidarPose, grid: SweepGrid, rng: np.random.Generator,
    max_range: float, range_noise: float, dropout: float,
) -> Scan:
    """Cast the sweep and turn hits into noisy returns (see the module docstring)."""
    dirs_velo = grid.directions()
    dirs = dirs_velo @ pose.rot.T
    t, index = cast_rays(prims, pose.origin, dirs, angular_tiles(prims, pose, grid))
    reflect = np.zeros(t.shape)
    cos_inc = np.zeros(t.shape)
    _surface_kernel(pose.origin, dirs, prims.kind, prims.rot, prims.centre, prims.half, prims.mat, ground,
                    t, index, reflect, cos_inc)  # fmt: skip
    # Draw every random number for every ray, hit or not, so the stream never depends on the scene.
    u_drop = rng.random(t.shape)
    noise = rng.normal(0.0, range_noise, t.shape)
    jitter = rng.normal(0.0, 0.02, t.shape)
    p_drop = dropout + 0.5 * np.clip(1 - cos_inc / 0.12, 0, 1) + 0.25 * (reflect < 0.08)
    keep = (index >= 0) & (t <= max_range) & (u_drop >= p_drop)
    r = t[keep] + noise[keep]
    points = np.empty((int(keep.sum()), 4), np.float32)
    points[:, :3] = r[:, None] * dirs_velo[keep]
    intensity = reflect[keep] * (0.6 + 0.6 * cos_inc[keep]) + jitter[keep]
    points[:, 3] = np.round(np.clip(intensity, 0, 1), 2)
    return Scan(points, prims.obj[index[keep]].astype(np.int32))


@njit(cache=True)
def _surface_kernel(
    origin: np.ndarray, dirs: np.ndarray, kind: np.ndarray, rot: np.ndarray, centre: np.ndarray, half: np.ndarray, mat: np.ndarray, ground: np.ndarray, t_buf: np.ndarray, idx_buf: np.ndarray, reflect: np.ndarray,
    cos_inc: np.ndarray,
) -> None:  # fmt: skip
    """Reflectivity and |cos(incidence)| at every hit of the sweep."""
    R, C = t_buf.shape
    for i in range(R):
        for j in range(C):
            k = idx_buf[i, j]
            if k < 0:
                continue
            t = t_buf[i, j]
            wx = origin[0] + t * dirs[i, j, 0] - centre[k, 0]
            wy = origin[1] + t * dirs[i, j, 1] - centre[k, 1]
            wz = origin[2] + t * dirs[i, j, 2] - centre[k, 2]
            lx = rot[k, 0, 0] * wx + rot[k, 1, 0] * wy + rot[k, 2, 0] * wz
            ly = rot[k, 0, 1] * wx + rot[k, 1, 1] * wy + rot[k, 2, 1] * wz
            lz = rot[k, 0, 2] * wx + rot[k, 1, 2] * wy + rot[k, 2, 2] * wz
            nlx, nly, nlz = normal_local(kind[k], half[k, 0], half[k, 1], half[k, 2], lx, ly, lz)
            c = 0.0
            for q in range(3):
                c += (rot[k, q, 0] * nlx + rot[k, q, 1] * nly + rot[k, q, 2] * nlz) * dirs[i, j, q]
            cos_inc[i, j] = abs(c)
            footprint = t * 0.003
            if int(mat[k, 6]) == PAT_GROUND:
                reflect[i, j] = ground_sample(ground, lx, lz, footprint)[4]
            else:
                reflect[i, j] = mat[k, 9]
