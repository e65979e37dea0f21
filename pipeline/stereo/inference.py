"""Full-resolution stereo inference of one frame: pad to a multiple of 64, run, crop back."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.stereo.images import crop_to_shape, normalize_images, pad_to_multiple
from pipeline.stereo.model import HD3Stereo

PAD_MULTIPLE = 64  # the coarsest pyramid level has stride 64


def synchronize(device: torch.device | str) -> None:
    """Wait for the device's queued work (CUDA); a no-op on the CPU. A string ("cuda", "cuda:1") is
    converted first, so a timing taken around a forward pass is honest whatever form the device has."""
    dev = torch.device(device)
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


@torch.no_grad()
def predict_disparity(model: HD3Stereo, left: np.ndarray, right: np.ndarray, fg: np.ndarray | None,
                      device: torch.device | str = "cpu", return_levels: bool = False) -> Any:  # fmt: skip
    """Disparity and confidence of one frame.

    ``left``/``right`` (H, W, 3) uint8 RGB; ``fg`` (H, W) bool foreground mask (split models; ignored
    by single-decoder models; None = all background). Returns ``disparity`` (H, W) float32 pixels (0 =
    invalid: the network predicted a non-positive value), ``confidence`` (H, W) float32 in [0, 1], and
    the forward time in seconds (padding and copies excluded; CUDA is synchronised around it).
    ``return_levels``: also return, fourth, the list over pyramid levels (coarse to fine) of each
    level's composed disparity bilinearly upsampled to (H, W), full-resolution pixels (diagnostics).
    """
    if left.shape != right.shape:
        raise ValueError(f"left {left.shape} and right {right.shape} images differ in size")
    h, w = left.shape[:2]
    model.eval()
    pair = torch.from_numpy(np.ascontiguousarray(np.stack([left, right]))).permute(0, 3, 1, 2)
    images, shape = pad_to_multiple(normalize_images(pair).to(device), PAD_MULTIPLE)
    mask = None
    if fg is not None:
        m = torch.from_numpy(np.ascontiguousarray(fg, dtype=np.float32))[None, None].to(device)
        mask, _ = pad_to_multiple(m, PAD_MULTIPLE, mode="constant")
    synchronize(device)
    start = time.perf_counter()
    out = model(images[:1], images[1:], mask)
    synchronize(device)
    seconds = time.perf_counter() - start
    if return_levels:
        levels = [F.interpolate(d, size=images.shape[-2:], mode="bilinear", align_corners=True)
                  for d in out["disparity_levels"]]  # fmt: skip
        level_maps = [crop_to_shape(d, shape)[0, 0].float().cpu().numpy() for d in levels]
    disparity = crop_to_shape(out["disparity"], shape)[0, 0].float().cpu().numpy()
    confidence = crop_to_shape(out["confidence"], shape)[0, 0].float().cpu().numpy()
    assert disparity.shape == (h, w)
    disparity = np.where(disparity > 0, disparity, 0.0).astype(np.float32)
    confidence = np.clip(confidence, 0.0, 1.0).astype(np.float32)
    if return_levels:
        return disparity, confidence, seconds, level_maps
    return disparity, confidence, seconds
