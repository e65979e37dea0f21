"""Density decoding (two-bin local expectation), confidence, GT densities on hand-built cases."""

from __future__ import annotations

import pytest
import torch

from pipeline.stereo.density import (
    density_confidence,
    density_to_residual,
    logits_to_residual,
    residual_to_density,
)


def _pixel(values: list[float]) -> torch.Tensor:
    return torch.tensor(values).view(1, -1, 1, 1)


def test_gt_density_splits_offset_between_neighbours() -> None:
    # residual disparity 1.25 px = offset -1.25: bins -2 (index 2) and -1 (index 3).
    dens = residual_to_density(torch.tensor([[[[1.25]]]]), 9)
    expected = torch.zeros(9)
    expected[2], expected[3] = 0.25, 0.75
    torch.testing.assert_close(dens.flatten(), expected)


@pytest.mark.parametrize(("residual", "index"), [(-4.0, 8), (4.0, 0), (-7.5, 8), (9.0, 0), (0.0, 4)])
def test_gt_density_at_and_beyond_range_ends(residual: float, index: int) -> None:
    dens = residual_to_density(torch.tensor([[[[residual]]]]), 9).flatten()
    assert dens[index] == 1.0 and dens.sum() == 1.0


def test_decode_inverts_gt_density_within_range() -> None:
    g = torch.Generator().manual_seed(0)
    residual = torch.rand(3, 1, 7, 9, generator=g) * 8 - 4
    residual[0, 0, 0, :3] = torch.tensor([-4.0, 4.0, 1.0])  # range ends and an integer
    back = density_to_residual(residual_to_density(residual, 9))
    torch.testing.assert_close(back, residual, atol=1e-6, rtol=0)


def test_decode_uses_only_the_heaviest_pair() -> None:
    # Pair (2, 3) holds 0.7; the far bin 8 must not pull the estimate (a full expectation would).
    p = _pixel([0.0, 0.05, 0.3, 0.4, 0.0, 0.0, 0.0, 0.0, 0.25])
    offset = (2 - 4) + 0.4 / 0.7
    torch.testing.assert_close(density_to_residual(p), torch.tensor([[[[-offset]]]]))


def test_logits_are_softmaxed_first() -> None:
    logits = torch.log(_pixel([0.0001, 0.0001, 0.0001, 0.0001, 0.6, 0.3, 0.0001, 0.0001, 0.0001]))
    prob = torch.softmax(logits, 1)
    torch.testing.assert_close(logits_to_residual(logits), density_to_residual(prob))
    assert abs(float(logits_to_residual(logits)) + 1 / 3) < 1e-3  # offset 0 + 0.3/0.9


def test_confidence_pair_and_max_on_hand_density() -> None:
    p = _pixel([0.0, 0.1, 0.3, 0.4, 0.2, 0.0, 0.0, 0.0, 0.0])
    assert float(density_confidence(p, "pair")) == pytest.approx(0.7)
    assert float(density_confidence(p, "max")) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="confidence mode"):
        density_confidence(p, "mean")  # type: ignore[arg-type]


def test_confidence_lies_in_unit_interval() -> None:
    prob = torch.softmax(torch.randn(2, 9, 5, 6) * 10, 1)
    for mode in ("pair", "max"):
        c = density_confidence(prob, mode)  # type: ignore[arg-type]
        assert c.shape == (2, 1, 5, 6) and (c >= 0).all() and (c <= 1).all()


def test_even_bin_count_is_an_error() -> None:
    with pytest.raises(ValueError, match="odd number"):
        density_to_residual(torch.ones(1, 8, 1, 1))
