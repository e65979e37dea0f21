"""Stereo model files: weights plus the :class:`StereoNetConfig` needed to rebuild the network."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from pipeline.stereo.model import HD3Stereo, StereoNetConfig
from pipeline.train.checkpoint import load_model, read_model_meta, save_model
from pipeline.train.errors import CheckpointError


def save_stereo_model(path: str | Path, model: HD3Stereo, config: StereoNetConfig, extra: dict[str, Any]) -> None:
    """Write ``model`` with ``meta = {"net": config fields, **extra}`` (JSON-compatible)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_model(Path(path), model, meta={"net": dataclasses.asdict(config), **extra})


def load_stereo_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[HD3Stereo, dict[str, Any]]:
    """Rebuild and load a model written by :func:`save_stereo_model`; raises CheckpointError naming the file."""
    meta = read_model_meta(Path(path))
    if "net" not in meta:
        raise CheckpointError(path, "not a stereo model file (its meta has no 'net' entry)")
    net: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["net"].items()}
    try:
        config = StereoNetConfig(**net)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(path, f"stereo network settings do not match this code: {exc}") from None
    model = HD3Stereo(config)
    load_model(Path(path), model, strict=True)
    return model.to(device).eval(), meta
