"""The IP-Basic kernels equal the published arrays, and names are checked."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.depth.kernels import KERNEL_NAMES, get_kernel

# Written out as they appear in the IP-Basic paper's code listing.
PUBLISHED = {
    "CROSS_KERNEL_3": [[0, 1, 0], [1, 1, 1], [0, 1, 0]],
    "CROSS_KERNEL_5": [
        [0, 0, 1, 0, 0],
        [0, 0, 1, 0, 0],
        [1, 1, 1, 1, 1],
        [0, 0, 1, 0, 0],
        [0, 0, 1, 0, 0],
    ],
    "DIAMOND_KERNEL_5": [
        [0, 0, 1, 0, 0],
        [0, 1, 1, 1, 0],
        [1, 1, 1, 1, 1],
        [0, 1, 1, 1, 0],
        [0, 0, 1, 0, 0],
    ],
    "CROSS_KERNEL_7": [
        [0, 0, 0, 1, 0, 0, 0],
        [0, 0, 0, 1, 0, 0, 0],
        [0, 0, 0, 1, 0, 0, 0],
        [1, 1, 1, 1, 1, 1, 1],
        [0, 0, 0, 1, 0, 0, 0],
        [0, 0, 0, 1, 0, 0, 0],
        [0, 0, 0, 1, 0, 0, 0],
    ],
    "DIAMOND_KERNEL_7": [
        [0, 0, 0, 1, 0, 0, 0],
        [0, 0, 1, 1, 1, 0, 0],
        [0, 1, 1, 1, 1, 1, 0],
        [1, 1, 1, 1, 1, 1, 1],
        [0, 1, 1, 1, 1, 1, 0],
        [0, 0, 1, 1, 1, 0, 0],
        [0, 0, 0, 1, 0, 0, 0],
    ],
}


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_shaped_kernels_match_published(name: str) -> None:
    k = get_kernel(name)
    assert k.dtype == np.uint8
    np.testing.assert_array_equal(k, np.array(PUBLISHED[name], dtype=np.uint8))


@pytest.mark.parametrize("size", [3, 5, 7, 9, 31])
def test_full_kernels_are_squares_of_ones(size: int) -> None:
    k = get_kernel(f"FULL_KERNEL_{size}")
    assert k.shape == (size, size) and k.dtype == np.uint8 and np.all(k == 1)


def test_names_cover_the_published_set() -> None:
    assert set(KERNEL_NAMES) == set(PUBLISHED) | {f"FULL_KERNEL_{s}" for s in (3, 5, 7, 9, 31)}


def test_unknown_name_raises() -> None:
    with pytest.raises(ValueError, match="DIAMOND_KERNEL_9"):
        get_kernel("DIAMOND_KERNEL_9")


def test_kernels_are_fresh_arrays() -> None:
    a = get_kernel("FULL_KERNEL_5")
    a[:] = 0
    assert np.all(get_kernel("FULL_KERNEL_5") == 1)
