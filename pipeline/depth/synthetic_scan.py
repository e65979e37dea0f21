"""A quick stand-in for a projected HDL-64E scan: a street of boxes ray-cast by 64 beams.

Used by tests and the completion benchmark to get sparse depth maps with KITTI's structure (beam rows
that thin out with distance, object edges, empty sky, occlusion between the LiDAR and the camera
viewpoint) without a dataset. It is not the synthetic KITTI world of :mod:`pipeline.synth`.

Frames: everything is in the rect camera frame (x right, y down, z forward, metres). The LiDAR sits
0.08 m above and 0.27 m behind the camera, as on the KITTI car; the road is the plane y = 1.65 m.
"""

from __future__ import annotations

import numpy as np

from pipeline.depth.projection import project_to_depth_map

#: A KITTI-like P2 (3, 4) for a 375 x 1242 image (pixels; translation in pixel-metres).
KITTI_LIKE_P2 = np.array(
    [
        [721.5377, 0.0, 609.5593, 44.85728],
        [0.0, 721.5377, 172.854, 0.2163791],
        [0.0, 0.0, 1.0, 0.002745884],
    ]
)
KITTI_IMAGE_SHAPE = (375, 1242)
LIDAR_ORIGIN = np.array([0.0, -0.08, -0.27])
ROAD_Y = 1.65


def hdl64_directions(azimuth_step_deg: float = 0.17, half_fov_deg: float = 45.0) -> np.ndarray:
    """(R, 3) unit ray directions of 64 beams (+2.0 .. -24.3 deg elevation) swept over +-half_fov."""
    elevation = np.deg2rad(np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.33, 32)]))
    azimuth = np.deg2rad(np.arange(-half_fov_deg, half_fov_deg, azimuth_step_deg))
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    dirs = np.stack([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)], axis=-1)
    return dirs.reshape(-1, 3)


def street_boxes(rng: np.random.Generator, n_cars: int = 8) -> np.ndarray:
    """(B, 6) axis-aligned boxes ``(x0, y0, z0, x1, y1, z1)`` (metres): parked cars and two facades."""
    boxes = [
        (-9.0, ROAD_Y - 8.0, 5.0, -8.0, ROAD_Y, 70.0),  # left facade
        (9.5, ROAD_Y - 6.0, 3.0, 10.5, ROAD_Y, 60.0),  # right facade
    ]
    for _ in range(n_cars):
        x = rng.choice([-5.5, -3.0, 3.0, 5.5]) + rng.uniform(-0.5, 0.5)
        z = rng.uniform(6.0, 55.0)
        boxes.append((x - 0.8, ROAD_Y - 1.5, z - 2.0, x + 0.8, ROAD_Y, z + 2.0))
    return np.asarray(boxes, dtype=np.float64)


def _ray_box_hits(origin: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(R,) nearest positive hit distance of each ray over all boxes (slab test); inf if none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs  # (R, 3)
        t0 = (boxes[None, :, :3] - origin) * inv[:, None, :]  # (R, B, 3)
        t1 = (boxes[None, :, 3:] - origin) * inv[:, None, :]
    t_near = np.nanmax(np.minimum(t0, t1), axis=2)
    t_far = np.nanmin(np.maximum(t0, t1), axis=2)
    hit = (t_far >= t_near) & (t_far > 0)
    t = np.where(hit, np.maximum(t_near, 0.0), np.inf)
    return np.min(t, axis=1) if t.shape[1] else np.full(dirs.shape[0], np.inf)


def synthetic_scan(seed: int = 0, max_range: float = 80.0, noise_m: float = 0.02) -> np.ndarray:
    """(M, 3) rect-frame points (metres) of one simulated 64-beam sweep of a street scene."""
    rng = np.random.default_rng(seed)
    dirs = hdl64_directions()
    t_box = _ray_box_hits(LIDAR_ORIGIN, dirs, street_boxes(rng))
    with np.errstate(divide="ignore"):
        t_road = np.where(dirs[:, 1] > 0, (ROAD_Y - LIDAR_ORIGIN[1]) / dirs[:, 1], np.inf)
    t = np.minimum(t_box, t_road)
    keep = t < max_range
    t = t[keep] + rng.normal(0.0, noise_m, size=int(np.count_nonzero(keep)))
    return LIDAR_ORIGIN + dirs[keep] * t[:, None]


def synthetic_sparse_depth(seed: int = 0) -> np.ndarray:
    """(375, 1242) float32 sparse depth (metres, 0 = empty) of :func:`synthetic_scan` seen through P2."""
    return project_to_depth_map(synthetic_scan(seed), KITTI_LIKE_P2, KITTI_IMAGE_SHAPE)
