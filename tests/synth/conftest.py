"""Shared fixtures: a few synthetic frames rendered once per test session (small scales keep it fast)."""

from __future__ import annotations

import pytest

from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import SynthFrame, render_frame


@pytest.fixture(scope="session")
def half_config() -> SynthConfig:
    """Scale 0.5 (about 620 x 187 pixels), full 360-degree LiDAR."""
    return SynthConfig(seed=7, scale=0.5)


@pytest.fixture(scope="session")
def frames_half(half_config: SynthConfig) -> list[SynthFrame]:
    """Frames 0..3 of ``half_config``."""
    return [render_frame(half_config, i) for i in range(4)]
