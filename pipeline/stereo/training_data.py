"""Stereo training samples from the stores: frames, depth GT and GT masks of one split.

A sample is a dict of NumPy arrays for one frame at its true size; :func:`augment_sample` turns it
into fixed-size tensors (random crop, optional swap-and-flip) with a keyed generator, so the training
loop's resume is exact. Shapes: H x W image, h x w crop.

Swap-and-flip (the paper's augmentation): the new left image is the mirrored right image and the new
right image the mirrored left one. Mirroring keeps disparities positive (a pixel of the mirrored right
view at u' matches the mirrored left view at u' - d), so the new targets are the mirrored right-view
GT disparity and mask, and the camera is the mirrored camera 3 (principal point ``W - 1 - c_u``,
x translation mirrored).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import focal_length, stereo_baseline
from pipeline.masks.gt import foreground_mask
from pipeline.stereo.images import normalize_images
from pipeline.store import DEPTH_GT, FRAMES, MASKS, StoreReader


class StereoFrameSet(Dataset[dict[str, Any]]):
    """Frames of ``split`` with GT disparity and the foreground mask of ``classes`` (both views).

    ``frames``, ``depth_gt``, ``masks``: store paths (masks: GT masks with ``instance_right``).
    ``indices``: frames to use (default all). Stores are opened lazily per process (DataLoader workers).
    """

    def __init__(self, frames: str, depth_gt: str, masks: str, split: str, classes: list[str],
                 indices: list[int] | None = None) -> None:  # fmt: skip
        self.paths = (str(frames), str(depth_gt), str(masks))
        self.split = split
        self.classes = list(classes)
        n = len(StoreReader(frames, FRAMES).split(split))
        self.indices = list(range(n)) if indices is None else list(indices)
        self._readers: tuple[Any, Any, Any] | None = None

    def __len__(self) -> int:
        return len(self.indices)

    def _open(self) -> tuple[Any, Any, Any]:
        if self._readers is None:
            f, d, m = self.paths
            self._readers = (StoreReader(f, FRAMES).split(self.split), StoreReader(d, DEPTH_GT).split(self.split),
                             StoreReader(m, MASKS).split(self.split))  # fmt: skip
        return self._readers

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_readers"] = None  # zarr handles stay in their process
        return state

    def __getitem__(self, item: int) -> dict[str, Any]:
        frames, depth, masks = self._open()
        i = self.indices[item]
        calib = Calibration.from_array(frames.frame("calib", i))
        types = masks.ragged("instances", i, "type")
        return {
            "frame": frames.frame_ids[i],
            "left": frames.map("left", i),
            "right": frames.map("right", i),
            "disparity": depth.map("disparity", i),
            "disparity_right": depth.map("disparity_right", i),
            "fg": foreground_mask(masks.map("instance", i), types, self.classes),
            "fg_right": foreground_mask(masks.map("instance_right", i), types, self.classes),
            "calib": calib,
        }


def _camera(calib: Calibration, view: str, width: int) -> tuple[float, float, np.ndarray]:
    """(f_u px, baseline m, P (3, 4)) of the sample's left camera: camera 2, or mirrored camera 3."""
    fu, _ = focal_length(calib)
    if view == "left":
        return fu, stereo_baseline(calib), calib.P2.copy()
    # u_m = W - 1 - u with x_m = -x: c_u -> W - 1 - c_u and t_x -> (W - 1) t_z - t_x
    p = calib.P3.copy()
    p[0, 2] = width - 1 - p[0, 2]
    p[0, 3] = (width - 1) * p[2, 3] - p[0, 3]
    return fu, stereo_baseline(calib), p


def augment_sample(sample: dict[str, Any], rng: np.random.Generator, crop: tuple[int, int] | None,
                   swap_flip: bool) -> dict[str, Any]:  # fmt: skip
    """Random crop (h, w) and, with probability 1/2 when ``swap_flip``, the swap-and-flip of the module doc.

    Returns tensors: ``left``/``right`` (3, h, w) normalised, ``disparity`` (1, h, w) px, ``fg`` (1, h, w)
    float, ``focal_u`` and ``baseline`` scalars, ``P2`` (3, 4) of the crop (principal point shifted).
    ``crop=None`` keeps the full frame (its size must then be the same for every sample of a batch).
    """
    h, w = sample["left"].shape[:2]
    flip = bool(swap_flip and rng.random() < 0.5)
    if flip:
        left, right = sample["right"][:, ::-1], sample["left"][:, ::-1]
        disp, fg = sample["disparity_right"][:, ::-1], sample["fg_right"][:, ::-1]
        fu, base, p = _camera(sample["calib"], "right", w)
    else:
        left, right, disp, fg = sample["left"], sample["right"], sample["disparity"], sample["fg"]
        fu, base, p = _camera(sample["calib"], "left", w)
    ch, cw = crop if crop is not None else (h, w)
    if ch > h or cw > w:
        raise ValueError(f"frame {sample['frame']}: crop {ch}x{cw} exceeds the image {h}x{w}")
    y0 = int(rng.integers(0, h - ch + 1))
    x0 = int(rng.integers(0, w - cw + 1))
    sl = (slice(y0, y0 + ch), slice(x0, x0 + cw))
    p = p.copy()
    # moving the crop origin shifts the principal point (and, through c * t_z, the translation term)
    p[0, 2] -= x0
    p[1, 2] -= y0
    p[0, 3] -= x0 * p[2, 3]
    p[1, 3] -= y0 * p[2, 3]
    images = torch.from_numpy(np.ascontiguousarray(np.stack([left[sl], right[sl]]))).permute(0, 3, 1, 2)
    norm = normalize_images(images)
    return {
        "left": norm[0],
        "right": norm[1],
        "disparity": torch.from_numpy(np.ascontiguousarray(disp[sl], dtype=np.float32))[None],
        "fg": torch.from_numpy(np.ascontiguousarray(fg[sl], dtype=np.float32))[None],
        "focal_u": torch.tensor(fu, dtype=torch.float64),
        "baseline": torch.tensor(base, dtype=torch.float64),
        "P2": torch.from_numpy(p),
    }
