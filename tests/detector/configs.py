"""The detector's library configs as conf/ declares them, for tests that build library objects directly:
the published PointRCNN (``conf/detector/pointrcnn.yaml`` with the sizes of ``conf/profile/paper.yaml``),
each with keyword overrides. The code holds no defaults of its own; these are the conf values."""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any

import yaml

from pipeline.detector.config import (
    AugmentConfig,
    DetectConfig,
    DetectorConfig,
    DetectorNetConfig,
    DetectorTrainConfig,
    ProposalConfig,
    TargetConfig,
)
from stages.config import load_section

CONF = Path(__file__).resolve().parents[2] / "conf"


@cache
def published() -> tuple[DetectorConfig, DetectorTrainConfig]:
    """Sections ``detector`` and ``profile.detector`` of the published detector (profile=paper)."""
    det = yaml.safe_load((CONF / "detector" / "pointrcnn.yaml").read_text())
    sizes = yaml.safe_load((CONF / "profile" / "paper.yaml").read_text())["detector"]
    return (load_section({"detector": det}, "detector", DetectorConfig),
            load_section({"detector": sizes}, "detector", DetectorTrainConfig))  # fmt: skip


def net(classes: tuple[str, ...] = ("Car",), **overrides: Any) -> DetectorNetConfig:
    return replace(DetectorNetConfig.build(classes, *published()), **overrides)


def targets(**overrides: Any) -> TargetConfig:
    return replace(TargetConfig.build(*published()), **overrides)


def augment(**overrides: Any) -> AugmentConfig:
    return replace(AugmentConfig.build(*published()), **overrides)


def train_proposals(**overrides: Any) -> ProposalConfig:
    return replace(published()[0].train_proposals, **overrides)


def detect(**overrides: Any) -> DetectConfig:
    return replace(published()[0].detect_config(), **overrides)
