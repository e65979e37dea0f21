"""Ground-truth disparity from depth, with the focal length and baseline of the frame's P2/P3."""

from __future__ import annotations

import numpy as np

from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import depth_to_disparity, focal_length, stereo_baseline


def disparity_from_depth(depth: np.ndarray, calib: Calibration) -> np.ndarray:
    """(H, W) float32 disparity (pixels, left image, 0 = invalid) from (H, W) depth (metres, 0 = invalid).

    ``d = f_u * b / z`` with ``f_u`` = P2[0, 0] and ``b`` the P2/P3 baseline (metres); pixels with
    ``z <= 0`` get 0. Raises ValueError when P2/P3 are not a rectified pair with a positive baseline.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be an (H, W) map, got shape {depth.shape}")
    f_u, _ = focal_length(calib)
    baseline = stereo_baseline(calib)
    return np.asarray(depth_to_disparity(depth.astype(np.float64), f_u, baseline), dtype=np.float32)
