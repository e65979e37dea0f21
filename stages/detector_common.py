"""What the detector stages share: where a group's clouds are, and the torch threads of a detector stage."""

from __future__ import annotations

from pathlib import Path

from pipeline.detector.config import DetectorTrainConfig


def clouds_path(clouds_dir: str, group: str) -> Path:
    return Path(clouds_dir) / f"{group}.zarr"


def set_threads(prof: DetectorTrainConfig) -> None:
    """torch's threads in this process: ``profile.detector.threads`` (0 leaves torch's default)."""
    import torch  # here, not at the top: the detect merge imports this module and needs no torch

    if prof.threads > 0:
        torch.set_num_threads(prof.threads)
