"""The KITTI-like stereo rig (calibration sampling) and the camera renderer (shading, sensor model).

Rig (scale 1, as KITTI's object calib files): colour cameras 2 and 3 with ``P = K [I | t]``, focal
about 707-722 px, camera 2 about 6 cm left of camera 0 and camera 3 about 0.53 m right of camera 2
(so ``P3[0,3]`` is about -339.5 px), a ``R0_rect`` of about 0.5 degrees, and a Velodyne whose
``Tr_velo_to_cam`` maps velo axes (x forward, y left, z up) to camera axes (x right, y down, z
forward) with the KITTI mounting offset (Velodyne about 0.27 m behind and 0.08 m above camera 0;
cameras 1.65 m and Velodyne 1.73 m above the road). Image sizes are KITTI's own (1224-1242 x
370-376). At ``scale`` s the images are ``round(s * size)`` and all P are ``Calibration.scaled(s)``.

Renderer: ray casting (:mod:`.raycast`) then, per pixel, texture (:mod:`.textures`), Lambertian
shading with a sun and a sky term, optical blur, exposure (each camera its own gain), gamma and
Gaussian sensor noise. Returned maps: colour, semantic class, instance id, projective depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit
from scipy.special import ndtri

from pipeline.geometry.calibration import Calibration
from pipeline.synth.primitives import Primitives, normal_local
from pipeline.synth.raycast import PinholeCamera, cast_camera
from pipeline.synth.textures import PAT_GROUND, fbm_2d, ground_sample, material_albedo

KITTI_IMAGE_SIZES = ((1242, 375), (1241, 376), (1238, 374), (1226, 370), (1224, 370))  # (W, H)
_SIZE_PROBABILITIES = (0.5, 0.15, 0.15, 0.1, 0.1)
SEM_SKY = 10
AMBIENT = 0.38  # sky light relative to the sun (scene radiance units)


def small_rotation(rng: np.random.Generator, min_deg: float, max_deg: float) -> np.ndarray:
    """(3, 3) rotation about a random axis by an angle uniform in [min_deg, max_deg] (Rodrigues)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(rng.uniform(min_deg, max_deg))
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


@dataclass(frozen=True)
class Rig:
    """A frame's sensors: ``calib`` at the render scale, the rendered image ``width`` x ``height``
    (pixels) and ``half_fov`` (rad), the left camera's horizontal half field of view computed at scale 1
    so that scene sampling does not depend on the render scale."""

    calib: Calibration
    width: int
    height: int
    half_fov: float


def sample_rig(rng: np.random.Generator, scale: float) -> Rig:
    """A KITTI-like calibration at ``scale`` with its image size (see the module docstring)."""
    idx = rng.choice(len(KITTI_IMAGE_SIZES), p=_SIZE_PROBABILITIES)
    width, height = KITTI_IMAGE_SIZES[idx]
    f = rng.uniform(707.0, 722.0)
    cu = width / 2 - 11.5 + rng.normal(0, 3.0)
    cv = height / 2 + rng.uniform(-16.0, -2.0)
    K = np.array([[f, 0, cu], [0, f, cv], [0, 0, 1.0]])
    t2 = np.array([0.0599 + rng.normal(0, 0.002), rng.normal(-0.0004, 0.0003), 0.00275 + rng.normal(0, 2e-4)])
    baseline = 0.5327 + rng.normal(0, 0.003)
    t3 = np.array([t2[0] - baseline, rng.normal(0.0024, 0.0004), 0.00273 + rng.normal(0, 2e-4)])
    proj = {name: K @ np.hstack([np.eye(3), t[:, None]])
            for name, t in (("P0", np.zeros(3)), ("P1", np.array([-0.5372, 0, 0])), ("P2", t2), ("P3", t3))}
    velo_axes = np.array([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]])  # velo (fwd, left, up) -> cam
    t_velo = np.array([-0.004, -0.076, -0.272]) + rng.normal(0, [0.004, 0.004, 0.008])
    t_imu = np.array([-0.8087, 0.3196, -0.7997]) + rng.normal(0, 0.005, 3)
    calib = Calibration(
        **proj, R0_rect=small_rotation(rng, 0.3, 0.8),
        Tr_velo_to_cam=np.hstack([small_rotation(rng, 0.3, 1.0) @ velo_axes, t_velo[:, None]]),
        Tr_imu_to_velo=np.hstack([small_rotation(rng, 0.05, 0.9), t_imu[:, None]]),
    )  # fmt: skip
    half_fov = float(np.arctan(max(cu, width - cu) / f))
    if scale != 1.0:
        calib = calib.scaled(scale)
    return Rig(calib, round(scale * width), round(scale * height), half_fov)


@dataclass
class ViewMaps:
    """One rendered view: ``radiance`` (H, W, 3) float32 linear scene radiance, ``semantic`` (H, W)
    uint8 Cityscapes train ids, ``instance`` (H, W) uint16 scene-object ids (0 = background) and
    ``depth`` (H, W) float32 projective depth in metres (0 = sky)."""

    radiance: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class Lighting:
    """``sun`` (3,) unit vector towards the sun (world frame); ``sky`` (7,) horizon RGB, zenith RGB,
    cloud seed; ``shadows`` (M, 6) contact-shadow rectangles on the ground, in ground-plane coordinates:
    centre (lateral, forward), unit heading (lateral, forward), half length, half width (metres)."""

    sun: np.ndarray
    sky: np.ndarray
    shadows: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))


def render_view(prims: Primitives, ground: np.ndarray, light: Lighting, cam: PinholeCamera) -> ViewMaps:
    """Ray-cast and shade one camera view of the scene (no sensor effects yet)."""
    t, index = cast_camera(prims, cam)
    radiance = np.zeros((cam.height, cam.width, 3), np.float32)
    semantic = np.zeros((cam.height, cam.width), np.uint8)
    instance = np.zeros((cam.height, cam.width), np.uint16)
    depth = np.zeros((cam.height, cam.width), np.float32)
    _shade_kernel(
        cam.fu, cam.fv, cam.cu, cam.cv, cam.centre, prims.kind, prims.rot, prims.centre, prims.half,
        prims.obj, prims.sem, prims.mat, ground, light.sun, light.sky, light.shadows, t, index,
        radiance, semantic, instance, depth,
    )  # fmt: skip
    return ViewMaps(radiance, semantic, instance, depth)


@njit(cache=True)
def _shade_kernel(
    fu: float, fv: float, cu: float, cv: float, cam_c: np.ndarray, kind: np.ndarray, rot: np.ndarray, centre: np.ndarray, half: np.ndarray, obj: np.ndarray, sem: np.ndarray,
    mat: np.ndarray, ground: np.ndarray, sun: np.ndarray, sky: np.ndarray, shadows: np.ndarray, t_buf: np.ndarray, idx_buf: np.ndarray, rgb: np.ndarray, sem_out: np.ndarray, inst_out: np.ndarray,
    depth_out: np.ndarray,
) -> None:  # fmt: skip
    H, W = t_buf.shape
    for i in range(H):
        for j in range(W):
            dx, dy, dz = (j - cu) / fu, (i - cv) / fv, 1.0
            dlen = np.sqrt(dx * dx + dy * dy + dz * dz)
            k = idx_buf[i, j]
            if k < 0:
                up = min(1.0, max(0.0, -dy / dlen * 2.5 + 0.05))
                cloud = value_sky(dx / dlen, dy / dlen, dz / dlen, sky)
                for q in range(3):
                    rgb[i, j, q] = (sky[q] + (sky[3 + q] - sky[q]) * up) * (0.85 + 0.3 * cloud)
                sem_out[i, j] = SEM_SKY
                continue
            t = t_buf[i, j]
            # hit point relative to the primitive centre, then into its local frame
            wx = cam_c[0] + t * dx - centre[k, 0]
            wy = cam_c[1] + t * dy - centre[k, 1]
            wz = cam_c[2] + t * dz - centre[k, 2]
            px = rot[k, 0, 0] * wx + rot[k, 1, 0] * wy + rot[k, 2, 0] * wz
            py = rot[k, 0, 1] * wx + rot[k, 1, 1] * wy + rot[k, 2, 1] * wz
            pz = rot[k, 0, 2] * wx + rot[k, 1, 2] * wy + rot[k, 2, 2] * wz
            nlx, nly, nlz = normal_local(kind[k], half[k, 0], half[k, 1], half[k, 2], px, py, pz)
            nx = rot[k, 0, 0] * nlx + rot[k, 0, 1] * nly + rot[k, 0, 2] * nlz
            ny = rot[k, 1, 0] * nlx + rot[k, 1, 1] * nly + rot[k, 1, 2] * nlz
            nz = rot[k, 2, 0] * nlx + rot[k, 2, 1] * nly + rot[k, 2, 2] * nlz
            dn = (nx * dx + ny * dy + nz * dz) / dlen
            if dn > 0:  # shade the side facing the ray
                nx, ny, nz, dn = -nx, -ny, -nz, -dn
            footprint = t * dlen / fu / max(-dn, 0.2)
            occlusion = 1.0
            if int(mat[k, 6]) == PAT_GROUND:
                r, g, b, cls, _ = ground_sample(ground, px, pz, footprint)
                occlusion = contact_shadow(shadows, px, pz)
            else:
                r, g, b = material_albedo(mat[k], px, py, pz, footprint)
                cls = sem[k]
            diffuse = max(0.0, nx * sun[0] + ny * sun[1] + nz * sun[2])
            light = (AMBIENT * (0.55 + 0.45 * max(0.0, -ny)) + diffuse) * occlusion
            rgb[i, j, 0], rgb[i, j, 1], rgb[i, j, 2] = r * light, g * light, b * light
            sem_out[i, j] = cls
            inst_out[i, j] = obj[k]
            depth_out[i, j] = t


@njit(cache=True)
def contact_shadow(shadows: np.ndarray, s: float, f: float) -> float:
    """Light factor in (0, 1] at ground point (lateral ``s``, forward ``f``): darkest under an object,
    fading to 1 within 0.5 m of its footprint (ambient occlusion, the same in both views)."""
    occlusion = 1.0
    for m in range(shadows.shape[0]):
        ds, df = s - shadows[m, 0], f - shadows[m, 1]
        a = abs(ds * shadows[m, 2] + df * shadows[m, 3]) - shadows[m, 4]
        b = abs(-ds * shadows[m, 3] + df * shadows[m, 2]) - shadows[m, 5]
        d = np.sqrt(max(a, 0.0) ** 2 + max(b, 0.0) ** 2)
        if d < 0.5:
            occlusion *= 1.0 - 0.6 * (1.0 - d / 0.5) ** 2
    return occlusion


@njit(cache=True)
def value_sky(x: float, y: float, z: float, sky: np.ndarray) -> float:
    """Cloud brightness in [0, 1) for a unit view direction: depends on the direction only, so the sky
    lies at infinity (zero disparity) in both views."""
    # Clouds on the sky dome: coordinates of the direction projected on a plane far above.
    h = max(-y, 0.02) + 0.08
    return fbm_2d(x / h * 0.8, z / h * 0.8, 1.0, 3, int(sky[6]), 0.0)


_GAMMA_LUT = (np.linspace(0.0, 1.0, 4097) ** (1 / 2.2) * 255.0).astype(np.float32)
# 256 equiprobable levels of a unit Gaussian (its quantiles): noise from one random byte per value.
_GAUSS_LUT = ndtri((np.arange(256) + 0.5) / 256).astype(np.float32)


def expose(
    radiance: np.ndarray, gain: float, blur_sigma: float, noise_sigma: float, rng: np.random.Generator
) -> np.ndarray:
    """Sensor model: optical blur, exposure ``gain``, gamma 2.2, Gaussian noise of ``noise_sigma`` 8-bit
    levels (quantised to 256 quantiles) -> (H, W, 3) uint8 RGB."""
    img = radiance
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma, borderType=cv2.BORDER_REFLECT)
    noise = rng.integers(0, 256, img.shape, dtype=np.uint8)
    out = np.empty(img.shape, np.uint8)
    _sensor_kernel(np.ascontiguousarray(img, np.float32), float(gain), noise,
                   _GAUSS_LUT * np.float32(noise_sigma), _GAMMA_LUT, out)  # fmt: skip
    return out


@njit(cache=True)
def _sensor_kernel(img: np.ndarray, gain: float, noise: np.ndarray, noise_lut: np.ndarray, gamma_lut: np.ndarray, out: np.ndarray) -> None:
    n = gamma_lut.shape[0] - 1
    flat, nflat, oflat = img.ravel(), noise.ravel(), out.ravel()
    for p in range(flat.shape[0]):
        x = min(max(flat[p] * gain, 0.0), 1.0) * n
        i = min(int(x), n - 1)
        v = gamma_lut[i] + (gamma_lut[i + 1] - gamma_lut[i]) * (x - i) + noise_lut[nflat[p]]
        oflat[p] = np.uint8(min(max(np.floor(v + 0.5), 0.0), 255.0))
