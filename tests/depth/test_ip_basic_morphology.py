"""IP-Basic on hand-built sparse maps whose morphology can be worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.depth import complete
from pipeline.depth.kernels import get_kernel


def _embed(kernel: np.ndarray, shape: tuple[int, int], centre: tuple[int, int]) -> np.ndarray:
    """(H, W) bool map with ``kernel``'s ones placed around ``centre``."""
    out = np.zeros(shape, dtype=bool)
    r = kernel.shape[0] // 2
    out[centre[0] - r : centre[0] + r + 1, centre[1] - r : centre[1] + r + 1] = kernel.astype(bool)
    return out


def _single_point(depth: float, shape: tuple[int, int] = (31, 31)) -> np.ndarray:
    sparse = np.zeros(shape, dtype=np.float32)
    sparse[shape[0] // 2, shape[1] // 2] = depth
    return sparse


def test_inversion_is_about_max_depth() -> None:
    _, steps = complete(_single_point(20.0), "fast", return_intermediates=True)
    s1 = steps["s1_inverted_depths"]
    assert s1[15, 15] == np.float32(80.0) and np.count_nonzero(s1) == 1
    _, steps = complete(_single_point(20.0), "fast", return_intermediates=True, max_depth=50.0)
    assert steps["s1_inverted_depths"][15, 15] == np.float32(30.0)


def test_fast_single_point_dilates_to_the_diamond() -> None:
    dense, steps = complete(_single_point(20.0), "fast", return_intermediates=True)
    diamond = _embed(get_kernel("DIAMOND_KERNEL_5"), (31, 31), (15, 15))
    np.testing.assert_array_equal(steps["s2_dilated_depths"], np.where(diamond, np.float32(80.0), 0))
    # A diamond is closed under a 5x5 closing: nothing changes.
    np.testing.assert_array_equal(steps["s3_closed_depths"], steps["s2_dilated_depths"])
    # The 7x7 hole fill grows it by 3 px in each direction (Chebyshev): diamond (+) 7x7 square.
    grown = np.zeros((31, 31), dtype=bool)
    for dr, dc in zip(*np.nonzero(get_kernel("DIAMOND_KERNEL_5")), strict=True):
        grown[dr + 13 - 3 : dr + 13 + 4, dc + 13 - 3 : dc + 13 + 4] = True
    np.testing.assert_array_equal(steps["s4_filled_depths"] > 0, grown)
    # After the blurs the point's depth comes back where the map is filled; nothing far away.
    assert dense[15, 15] == pytest.approx(20.0, abs=1e-4)
    assert not dense[:5].any() and not dense[:, :5].any()


def test_custom_kernel_option_changes_the_first_dilation() -> None:
    _, steps = complete(_single_point(20.0), "fast", return_intermediates=True, custom_kernel="FULL_KERNEL_3")
    np.testing.assert_array_equal(steps["s2_dilated_depths"] > 0, _embed(np.ones((3, 3)), (31, 31), (15, 15)))


def test_closing_bridges_a_one_pixel_gap_between_two_points() -> None:
    sparse = np.zeros((21, 31), dtype=np.float32)
    sparse[10, 10] = sparse[10, 16] = 20.0  # diamonds span columns 8..12 and 14..18 on row 10
    _, steps = complete(sparse, "fast", return_intermediates=True)
    assert steps["s2_dilated_depths"][10, 13] == 0
    assert steps["s3_closed_depths"][10, 13] == np.float32(80.0)


def test_hole_fill_takes_the_nearest_neighbouring_depth() -> None:
    sparse = np.zeros((21, 31), dtype=np.float32)
    sparse[10, 10] = 10.0  # diamond to column 12
    sparse[10, 20] = 20.0  # diamond from column 18: a 5 px gap the closing cannot bridge
    _, steps = complete(sparse, "fast", return_intermediates=True)
    assert steps["s3_closed_depths"][10, 15] == 0
    # The 7x7 window at column 15 reaches both diamonds: the larger inverted value, the nearer depth.
    assert steps["s4_filled_depths"][10, 15] == np.float32(90.0)


def _lower_half(depth: float, shape: tuple[int, int] = (40, 30)) -> np.ndarray:
    sparse = np.zeros(shape, dtype=np.float32)
    sparse[20:] = depth  # returns only in the lower half, like a LiDAR below the image top
    return sparse


@pytest.mark.parametrize("method", ["fast", "multiscale"])
def test_top_extrapolation(method: str) -> None:
    plain = complete(_lower_half(15.0), method)
    assert not plain[:10].any()  # no returns up there: stays empty
    np.testing.assert_allclose(plain[20:], 15.0, atol=1e-4)
    extended = complete(_lower_half(15.0), method, extrapolate=True)
    np.testing.assert_allclose(extended, 15.0, atol=1e-4)


def test_fast_without_extrapolation_grows_upwards_by_the_kernel_reach() -> None:
    # Diamond (2 rows) + 7x7 fill (3 rows) reach row 15; the 5x5 median keeps rows with >= 3 of 5 filled.
    plain = complete(_lower_half(15.0), "fast")
    assert not plain[:15].any()
    assert np.all(plain[15:] > 0)


@pytest.mark.parametrize(
    ("depth", "kernel"),
    [
        (10.0, "CROSS_KERNEL_7"),
        (15.0, "CROSS_KERNEL_7"),  # bin edges belong to the nearer bin
        (15.01, "CROSS_KERNEL_5"),
        (30.0, "CROSS_KERNEL_5"),
        (30.01, "CROSS_KERNEL_3"),
        (60.0, "CROSS_KERNEL_3"),
    ],
)
def test_multiscale_bins_pick_their_kernel(depth: float, kernel: str) -> None:
    _, steps = complete(_single_point(depth), "multiscale", return_intermediates=True)
    s2 = steps["s2_dilated_depths"]
    np.testing.assert_array_equal(s2 > 0, _embed(get_kernel(kernel), (31, 31), (15, 15)))
    assert np.all(s2[s2 > 0] == np.float32(100.0 - np.float32(depth)))


def test_multiscale_kernel_options() -> None:
    _, steps = complete(
        _single_point(10.0), "multiscale", return_intermediates=True, dilation_kernel_near="DIAMOND_KERNEL_7"
    )
    np.testing.assert_array_equal(
        steps["s2_dilated_depths"] > 0, _embed(get_kernel("DIAMOND_KERNEL_7"), (31, 31), (15, 15))
    )


def test_multiscale_near_dilation_overwrites_far() -> None:
    sparse = np.zeros((31, 31), dtype=np.float32)
    sparse[15, 15] = 10.0  # near: a 7-wide cross over row 15, columns 12..18
    sparse[15, 17] = 50.0  # far: a 3-wide cross around (15, 17)
    _, steps = complete(sparse, "multiscale", return_intermediates=True)
    s2 = steps["s2_dilated_depths"]
    assert s2[15, 17] == np.float32(90.0)  # the near dilation wins, even over the far return itself
    assert s2[15, 18] == np.float32(90.0)
    assert s2[14, 17] == np.float32(50.0) and s2[16, 17] == np.float32(50.0)  # only the far cross here


def test_multiscale_does_not_fill_above_the_top_pixel_without_extrapolation() -> None:
    sparse = np.zeros((40, 30), dtype=np.float32)
    sparse[25:, :] = 40.0
    sparse[10, 15] = 40.0  # one isolated high return (a pole top)
    dense = complete(sparse, "multiscale")
    assert not dense[:8].any()  # above every column's first return: never filled
