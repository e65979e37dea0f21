"""Baselines a learned stereo network must beat: OpenCV's semi-global matching (StereoSGBM) and the
trivial predictors of :func:`pipeline.eval.stereo.trivial_disparity_priors` (median disparity,
median disparity per image row).

SGBM leaves pixels without a match (occlusions, the left border where the search range leaves the
image, matches rejected by the uniqueness or left-right check). As is usual when SGBM is scored
densely (the KITTI devkit's background interpolation), :func:`fill_along_rows` fills each of them
along its image row with the smaller (farther) of the nearest valid disparities to its left and right;
the fraction of pixels that had no match is reported separately (``no_match_rate``).

Shapes: images (H, W, 3) uint8 RGB, disparity maps (H, W) float32 pixels of the left image, 0 =
invalid, positive = the match lies ``d`` px to the left in the right image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

SGBM_MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "hh": cv2.STEREO_SGBM_MODE_HH,
              "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY}  # fmt: skip


@dataclass(frozen=True)
class SgbmSettings:
    """OpenCV StereoSGBM parameters (min disparity 0). ``P1 = p1_scale * 3 * block_size ** 2`` and
    likewise ``P2`` (OpenCV's recommended form for 3-channel images); ``num_disparities`` a positive
    multiple of 16; ``block_size`` odd; ``mode`` one of :data:`SGBM_MODES`."""

    num_disparities: int = 64
    block_size: int = 5
    p1_scale: int = 8
    p2_scale: int = 32
    uniqueness_ratio: int = 10
    disp12_max_diff: int = 1
    speckle_window_size: int = 100
    speckle_range: int = 2
    mode: str = "sgbm"

    def __post_init__(self) -> None:
        if self.num_disparities < 16 or self.num_disparities % 16:
            raise ValueError(f"num_disparities must be a positive multiple of 16, got {self.num_disparities}")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and >= 1, got {self.block_size}")
        if self.p2_scale <= self.p1_scale:
            raise ValueError(f"SGBM needs P2 > P1, got p1_scale {self.p1_scale} and p2_scale {self.p2_scale}")
        if self.mode not in SGBM_MODES:
            raise ValueError(f"mode must be one of {sorted(SGBM_MODES)}, got {self.mode!r}")


def sgbm_raw(left: np.ndarray, right: np.ndarray, settings: SgbmSettings) -> np.ndarray:
    """SGBM disparity (H, W) float32 px of the left image, 0 where SGBM found no match."""
    if left.shape != right.shape or left.ndim != 3 or left.shape[2] != 3:
        raise ValueError(f"left {left.shape} and right {right.shape} must be two (H, W, 3) images of one size")
    s = settings
    matcher = cv2.StereoSGBM_create(  # type: ignore[attr-defined]
        minDisparity=0, numDisparities=s.num_disparities, blockSize=s.block_size,
        P1=s.p1_scale * 3 * s.block_size**2, P2=s.p2_scale * 3 * s.block_size**2,
        disp12MaxDiff=s.disp12_max_diff, uniquenessRatio=s.uniqueness_ratio,
        speckleWindowSize=s.speckle_window_size, speckleRange=s.speckle_range, mode=SGBM_MODES[s.mode],
    )  # fmt: skip
    # OpenCV wants BGR; the channel order only matters for the colour-to-cost conversion, keep it faithful
    fixed = matcher.compute(np.ascontiguousarray(left[..., ::-1]), np.ascontiguousarray(right[..., ::-1]))
    disp = fixed.astype(np.float32) / 16.0  # fixed point with 4 fractional bits; no match: -1
    return np.where(disp > 0, disp, 0.0).astype(np.float32)


def fill_along_rows(disparity: np.ndarray) -> np.ndarray:
    """Fill the zeros of a (H, W) disparity map along each row with min(nearest valid left, nearest
    valid right); at a row's ends the one valid neighbour; rows with no valid pixel stay 0."""
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got {d.shape}")
    h, w = d.shape
    valid = d > 0
    cols = np.broadcast_to(np.arange(w), (h, w))
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)  # last valid at or before u
    right_idx = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]  # first at/after u
    rows = np.arange(h)[:, None]
    left_val = np.where(left_idx >= 0, d[rows, np.clip(left_idx, 0, w - 1)], np.inf)
    right_val = np.where(right_idx < w, d[rows, np.clip(right_idx, 0, w - 1)], np.inf)
    fill = np.minimum(left_val, right_val)
    out = np.where(valid, d, np.where(np.isfinite(fill), fill, 0.0))
    return out.astype(np.float32)


def sgbm_disparity(left: np.ndarray, right: np.ndarray, settings: SgbmSettings) -> tuple[np.ndarray, np.ndarray]:
    """SGBM disparity filled along rows (H, W) float32 px, and the (H, W) bool mask of no-match pixels."""
    raw = sgbm_raw(left, right, settings)
    return fill_along_rows(raw), raw <= 0
