"""Stereo tests run torch on one thread: the tiny test networks are dominated by per-op overhead,
and two threads contending with other processes on a 2-core machine make them many times slower."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True)
def _single_torch_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
