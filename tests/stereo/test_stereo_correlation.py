"""1-D cost volume against a direct loop, its sign convention, and disparity warping."""

from __future__ import annotations

import pytest
import torch

from pipeline.stereo.correlation import correlation_1d, upsample_disparity, warp_by_disparity


def _loop_correlation(left: torch.Tensor, right: torch.Tensor, r: int) -> torch.Tensor:
    b, c, h, w = left.shape
    out = torch.zeros(b, 2 * r + 1, h, w, dtype=torch.float64)
    for n in range(b):
        for k in range(2 * r + 1):
            for y in range(h):
                for x in range(w):
                    xr = x + k - r
                    if 0 <= xr < w:
                        products = [float(left[n, ch, y, x] * right[n, ch, y, xr]) for ch in range(c)]
                        out[n, k, y, x] = sum(products) / c
    return out


@pytest.mark.parametrize("r", [1, 4])
def test_correlation_matches_loop(r: int) -> None:
    g = torch.Generator().manual_seed(0)
    left, right = torch.randn(2, 2, 5, 3, 11, generator=g)
    got = correlation_1d(left, right, r)
    assert got.shape == (2, 2 * r + 1, 3, 11)
    torch.testing.assert_close(got.double(), _loop_correlation(left, right, r), atol=1e-6, rtol=1e-6)


def test_positive_disparity_peaks_at_channel_r_minus_d() -> None:
    # The right view sees a scene point at x - d when the left view sees it at x.
    g = torch.Generator().manual_seed(1)
    right = torch.randn(1, 16, 4, 40, generator=g)
    d = 3
    left = torch.zeros_like(right)
    left[..., d:] = right[..., :-d]
    cost = correlation_1d(left, right, 4)
    assert (cost[0, :, :, 10:30].argmax(0) == 4 - d).all()


def test_warp_integer_disparity_aligns_views_and_zeroes_outside() -> None:
    g = torch.Generator().manual_seed(2)
    right = torch.randn(2, 3, 5, 20, generator=g)
    disp = torch.full((2, 1, 5, 20), 2.0)
    warped = warp_by_disparity(right, disp)
    torch.testing.assert_close(warped[..., 2:], right[..., :-2])
    assert (warped[..., :2] == 0).all()  # sources at x - 2 < 0 lie outside the right image


def test_warp_fractional_disparity_is_linear() -> None:
    right = torch.arange(10.0).view(1, 1, 1, 10).repeat(1, 1, 2, 1)
    warped = warp_by_disparity(right, torch.full((1, 1, 2, 10), 0.25))
    torch.testing.assert_close(warped[..., 1:], right[..., 1:] - 0.25)


def test_upsample_disparity_scales_values() -> None:
    d = torch.full((1, 1, 3, 4), 1.5)
    up = upsample_disparity(d)
    assert up.shape == (1, 1, 6, 8)
    torch.testing.assert_close(up, torch.full_like(up, 3.0))


def test_bad_shapes_are_errors() -> None:
    with pytest.raises(ValueError, match="one shape"):
        correlation_1d(torch.zeros(1, 2, 3, 4), torch.zeros(1, 2, 3, 5))
    with pytest.raises(ValueError, match="disparity"):
        warp_by_disparity(torch.zeros(1, 2, 3, 4), torch.zeros(1, 2, 3, 4))
