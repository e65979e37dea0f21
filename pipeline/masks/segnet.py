"""The segmentation network of ``masks=learned``: a U-Net style encoder-decoder (Ronneberger et al. 2015).

Input (B, 3, H, W) normalised RGB (:func:`normalize_image`); output (B, K, H, W) class logits, K =
background + the object classes of the GT masks. ``H`` and ``W`` need not be multiples of anything:
:func:`SegNet.forward` pads to a multiple of ``2 ** levels`` and crops back; with ``input_scale`` < 1
it runs on a resized copy of the image and resizes the logits back to (H, W).

Size: ``width`` scales every channel count (``base_channels * 2 ** i * width`` at level i). At
``width=1`` (``profile=paper``) the encoder has 32/64/128/256/512 channels and about 7.8 M
parameters -- the size of the original U-Net class; ``cpu_small`` uses ``width=0.25`` (about 0.5 M).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pipeline.train.checkpoint import load_model, read_model_meta, save_model
from pipeline.train.errors import CheckpointError

MEAN, STD = 0.45, 0.25  # per-channel normalisation of [0, 1] intensities


@dataclass(frozen=True)
class SegNetConfig:
    """``classes``: output class names, index 0 = ``background``; ``levels``: downsamplings;
    ``input_scale``: the network sees the image resized by this factor and its logits are resized back
    (bilinear), so 0.5 costs a quarter of the compute at full-resolution outputs."""

    classes: tuple[str, ...]
    width: float = 1.0
    base_channels: int = 32
    levels: int = 4
    input_scale: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "classes", tuple(self.classes))
        if len(self.classes) < 2 or self.classes[0] != "background":
            raise ValueError(f"segmentation classes must start with 'background' and hold a class: {self.classes}")
        if self.width <= 0 or self.levels < 1 or self.base_channels < 1 or not 0 < self.input_scale <= 1:
            raise ValueError(f"invalid segmentation network size: {self}")

    def channels(self) -> list[int]:
        return [max(4, int(round(self.base_channels * 2**i * self.width))) for i in range(self.levels + 1)]


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
    )  # fmt: skip


class SegNet(nn.Module):
    """Encoder (conv blocks, max-pool) and decoder (bilinear upsampling, skip concatenation, conv blocks)."""

    def __init__(self, config: SegNetConfig) -> None:
        super().__init__()
        self.config = config
        ch = config.channels()
        self.down = nn.ModuleList([_block(3, ch[0])] + [_block(ch[i - 1], ch[i]) for i in range(1, len(ch))])
        self.up = nn.ModuleList([_block(ch[i + 1] + ch[i], ch[i]) for i in reversed(range(len(ch) - 1))])
        self.head = nn.Conv2d(ch[0], len(config.classes), 1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        h, w = image.shape[-2:]
        s = self.config.input_scale
        if s != 1.0:
            small = (max(1, round(h * s)), max(1, round(w * s)))
            logits = self._forward(F.interpolate(image, size=small, mode="bilinear", align_corners=False,
                                                 antialias=True))  # fmt: skip
            return F.interpolate(logits, size=(h, w), mode="bilinear", align_corners=False)
        return self._forward(image)

    def _forward(self, image: torch.Tensor) -> torch.Tensor:
        h, w = image.shape[-2:]
        m = 2**self.config.levels
        ph, pw = (-h) % m, (-w) % m
        x = F.pad(image, (0, pw, 0, ph), mode="replicate") if ph or pw else image
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        skips.pop()
        for block in self.up:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return self.head(x)[..., :h, :w]


def normalize_image(image: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 RGB -> (3, H, W) float32 tensor ``(x / 255 - 0.45) / 0.25``."""
    t = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 255.0
    return (t - MEAN) / STD


def save_seg_model(path: str | Path, model: SegNet, extra: dict[str, Any]) -> None:
    """Write ``model`` with ``meta = {"segnet": config fields, **extra}``."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    net = dataclasses.asdict(model.config)
    net["classes"] = list(net["classes"])
    save_model(Path(path), model, meta={"segnet": net, **extra})


def load_seg_model(path: str | Path, device: str = "cpu") -> tuple[SegNet, dict[str, Any]]:
    """Rebuild and load a model written by :func:`save_seg_model`; raises CheckpointError naming the file."""
    meta = read_model_meta(Path(path))
    if "segnet" not in meta:
        raise CheckpointError(path, "not a segmentation model file (its meta has no 'segnet' entry)")
    try:
        config = SegNetConfig(**meta["segnet"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(path, f"segmentation network settings do not match this code: {exc}") from None
    model = SegNet(config)
    load_model(Path(path), model, strict=True)
    return model.to(device).eval(), meta
