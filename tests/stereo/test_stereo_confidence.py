"""Confidence by hand: a sharply peaked density is confident, a flat one is not; the evaluator's
confidence analysis (bins, monotonicity, distance bands) on hand-made errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.eval.stereo import StereoEvaluator, average_ranks, band_names, monotone_bins, spearman
from pipeline.stereo.density import density_confidence


def _density(values: list[float]) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64).reshape(1, -1, 1, 1)


def test_peaked_density_is_confident_and_flat_is_not() -> None:
    k = 9
    peaked = _density([0, 0, 0, 0.9, 0.1, 0, 0, 0, 0])
    flat = _density([1 / k] * k)
    # pair mode: mass of the heaviest adjacent pair -- 0.9 + 0.1 = 1, and 2/9 for the flat density
    assert float(density_confidence(peaked, "pair")) == pytest.approx(1.0)
    assert float(density_confidence(flat, "pair")) == pytest.approx(2 / 9)
    assert float(density_confidence(peaked, "max")) == pytest.approx(0.9)
    assert float(density_confidence(flat, "max")) == pytest.approx(1 / 9)
    # from logits: a spike of +10 over 8 zeros has softmax mass e^10 / (e^10 + 8) at the peak
    logits = torch.zeros(1, k, 1, 1, dtype=torch.float64)
    logits[0, 4] = 10.0
    top = math.exp(10) / (math.exp(10) + 8)
    assert float(density_confidence(torch.softmax(logits, 1), "pair")) == pytest.approx(top + (1 - top) / 8)


def test_monotone_bins_ignores_sparse_bins() -> None:
    rows = [{"confidence_lo": lo, "pixels": n, "error_median": e}
            for lo, n, e in [(0.1, 100, 5.0), (0.2, 100, 3.0), (0.3, 1, 9.0), (0.4, 100, 1.0)]]  # fmt: skip
    assert monotone_bins(rows, 0.01) == {"monotone": True, "bins_checked": 3, "rises_at": []}
    rows[3]["error_median"] = 4.0
    assert monotone_bins(rows, 0.01)["rises_at"] == [0.4]


def test_confidence_per_distance_band() -> None:
    ev = StereoEvaluator(far_depth=20.0, bin_width=0.5, bands=(20.0, 40.0))
    fu, b = 100.0, 0.5  # disparity = 50 / depth
    gt = np.array([[10.0, 10.0, 30.0, 50.0]], np.float32)  # one pixel per band, plus one more near
    gt_disp = 50.0 / gt
    err = np.array([[0.1, 2.0, 0.05, 0.01]], np.float32)
    conf = np.array([[0.9, 0.2, 0.8, 0.7]], np.float32)
    ev.add(gt_disp + err, conf, gt, np.ones_like(gt, bool), fu, b)
    bands = ev.confidence_by_band()
    assert list(bands) == band_names((20.0, 40.0)) == ["0-20m", "20-40m", "40+m"]
    assert [bands[n]["pixels"] for n in bands] == [2, 1, 1]
    assert bands["0-20m"]["fraction_above_half"] == pytest.approx(0.5)
    assert bands["0-20m"]["error_median_per_bin"] == pytest.approx([2.0, 0.1], rel=1e-4)
    r = ev.result()["confidence"]
    assert r["pixels"] == 4 and r["fraction_above_half"] == pytest.approx(0.75)
    # ranks: conf (4, 1, 3, 2), err (3, 4, 2, 1): d = (1, -3, 1, 1), rho = 1 - 6 * 12 / (4 * 15) = -0.2
    assert r["spearman"] == pytest.approx(-0.2)
    assert set(r["bands"]) == {"0-20m", "20-40m", "40+m"}


def test_timing_synchronises_cuda_for_a_device_string(monkeypatch: pytest.MonkeyPatch) -> None:
    from pipeline.stereo import inference

    calls: list[torch.device] = []
    monkeypatch.setattr(torch.cuda, "synchronize", lambda dev=None: calls.append(dev))
    inference.synchronize("cuda:0")  # the stages pass strings from params
    inference.synchronize(torch.device("cuda"))
    inference.synchronize("cpu")
    assert calls == [torch.device("cuda:0"), torch.device("cuda")]


def test_spearman_by_hand_and_with_scipy_on_ties() -> None:
    """Average ranks by hand: (10, 20, 20, 30) -> (1, 2.5, 2.5, 4); rho of a reversed order is -1; on
    random values with many ties bit for bit ``scipy.stats.spearmanr``; degenerate inputs are NaN."""
    from scipy.stats import spearmanr

    assert average_ranks(np.array([20.0, 10.0, 30.0, 20.0])).tolist() == [2.5, 1.0, 4.0, 2.5]
    assert spearman(np.arange(5.0), -np.arange(5.0)) == pytest.approx(-1.0)
    rng = np.random.default_rng(0)
    a = rng.integers(0, 7, 500).astype(np.float32)  # many ties
    b = (a + rng.normal(0, 3, 500)).round()
    assert spearman(a, b) == float(spearmanr(a, b).statistic)  # the same floating-point operations
    assert math.isnan(spearman(np.ones(5), np.arange(5.0))) and math.isnan(spearman(np.arange(2.0), np.arange(2.0)))
    assert math.isnan(spearman(np.r_[np.arange(4.0), np.nan], np.arange(5.0)))
