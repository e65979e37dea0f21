"""Input preparation for the stereo network: ImageNet normalisation, padding to 64, cropping back.

Padding goes to the bottom and right only, so pixel (u, v) of the padded image is pixel (u, v) of
the original and the calibration (P2) stays valid for back-projection.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F

#: ImageNet channel statistics (RGB) that HD3 normalises its inputs with.
IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

PadMode = Literal["constant", "replicate", "reflect"]


def normalize_images(images: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB images -> float32 ImageNet-normalised ``(x - mean) / std``.

    uint8 input is read as 0..255, float input as 0..1.
    """
    if images.dim() != 4 or images.shape[1] != 3:
        raise ValueError(f"images must be (B, 3, H, W) RGB, got {tuple(images.shape)}")
    x = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
    mean = torch.tensor(IMAGENET_MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def padded_size(height: int, width: int, multiple: int = 64) -> tuple[int, int]:
    """The smallest (H', W') >= (height, width) that are multiples of ``multiple``."""
    if multiple < 1:
        raise ValueError(f"multiple must be >= 1, got {multiple}")
    return -(-height // multiple) * multiple, -(-width // multiple) * multiple


def pad_to_multiple(x: torch.Tensor, multiple: int = 64, mode: PadMode = "replicate"
                    ) -> tuple[torch.Tensor, tuple[int, int]]:
    """Pad (B, C, H, W) at the bottom/right to multiples of ``multiple``.

    Returns the padded tensor and the original ``(H, W)`` for :func:`crop_to_shape`. ``mode``
    "constant" pads with 0 (use it for masks and disparities); "replicate" (default, for images)
    repeats the border; "reflect" mirrors it. Integer and bool tensors are padded with
    "constant" only.
    """
    if x.dim() != 4:
        raise ValueError(f"expected (B, C, H, W), got {tuple(x.shape)}")
    h, w = x.shape[-2:]
    hp, wp = padded_size(h, w, multiple)
    if (hp, wp) == (h, w):
        return x, (h, w)
    pad = (0, wp - w, 0, hp - h)
    if mode == "constant":
        return F.pad(x, pad, mode="constant", value=0), (h, w)
    if not torch.is_floating_point(x):
        raise ValueError(f"mode {mode!r} needs a float tensor; pad integer/bool maps with 'constant'")
    return F.pad(x, pad, mode=mode), (h, w)


def crop_to_shape(x: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    """Crop (..., H', W') back to the top-left (..., H, W) given by ``shape``."""
    h, w = shape
    if x.shape[-2] < h or x.shape[-1] < w:
        raise ValueError(f"cannot crop {tuple(x.shape[-2:])} to the larger {shape}")
    return x[..., :h, :w]
