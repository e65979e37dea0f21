"""Stereo baselines on hand-made inputs: SGBM on a pair with a known disparity, the row fill, the
trivial (median, row-median) predictors."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.eval.stereo import trivial_disparity_priors
from pipeline.eval.stereo_baselines import SgbmSettings, fill_along_rows, sgbm_disparity, sgbm_raw


def _textured_pair(h: int, w: int, d: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A random-texture left image and the right image of a fronto-parallel plane at disparity ``d``:
    left pixel u matches right pixel u - d, so right[:, x] = left[:, x + d]."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (h // 2 + 1, (w + d) // 2 + 1, 3)).astype(np.uint8)
    wide = np.repeat(np.repeat(coarse, 2, 0), 2, 1)[:h, : w + d]  # 2x2 blobs: matchable texture
    left = np.ascontiguousarray(wide[:, :w])
    right = np.ascontiguousarray(wide[:, d : w + d])
    return left, right


@pytest.mark.parametrize("d", [5, 12])
def test_sgbm_recovers_a_known_constant_disparity(d: int) -> None:
    left, right = _textured_pair(48, 160, d)
    settings = SgbmSettings(num_disparities=32, block_size=5)
    raw = sgbm_raw(left, right, settings)
    inner = raw[8:-8, 40:-8]  # away from the left border (no search range) and the image edges
    matched = inner > 0
    assert matched.mean() > 0.9
    assert np.median(np.abs(inner[matched] - d)) < 0.25
    filled, missing = sgbm_disparity(left, right, settings)
    assert (filled > 0).all()  # every row has a match, so the fill leaves no hole
    assert missing.mean() > 0  # the left border has no match: counted, not hidden
    assert np.array_equal(missing, raw <= 0)
    assert np.abs(filled[8:-8, 40:-8] - d).mean() < 0.5


def test_fill_along_rows_takes_the_farther_neighbour() -> None:
    d = np.array([[0, 5, 0, 0, 2, 0], [0, 0, 0, 0, 0, 0], [3, 0, 7, 0, 0, 0]], np.float32)
    out = fill_along_rows(d)
    assert out.tolist() == [[5, 5, 2, 2, 2, 2], [0, 0, 0, 0, 0, 0], [3, 3, 7, 7, 7, 7]]


def test_sgbm_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="multiple of 16"):
        SgbmSettings(num_disparities=40)
    with pytest.raises(ValueError, match="odd"):
        SgbmSettings(block_size=4)
    with pytest.raises(ValueError, match="mode"):
        SgbmSettings(mode="bm")


def test_row_median_and_median_priors_by_hand() -> None:
    a = np.array([[1, 2, 0], [10, 0, 0], [0, 0, 0]], np.float32)  # row 2 has no GT anywhere
    b = np.array([[3, 0, 0], [20, 30, 0], [0, 0, 0]], np.float32)
    overall, rows = trivial_disparity_priors([a, b])
    assert overall == pytest.approx(np.median([1, 2, 10, 3, 20, 30]))  # 6.5
    assert rows.tolist() == pytest.approx([2.0, 20.0, 6.5])
