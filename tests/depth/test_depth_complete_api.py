"""The ``complete`` entry point: options, input handling, output invariants on realistic scans."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.depth import FastOptions, MultiscaleOptions, complete, make_options
from pipeline.depth.synthetic_scan import synthetic_sparse_depth

FAST_STEPS = [f"s{i}_{n}" for i, n in enumerate(
    ["depths_in", "inverted_depths", "dilated_depths", "closed_depths", "filled_depths", "extended_depths",
     "median_depths", "blurred_depths", "inverted_depths", "depths_out"])]  # fmt: skip
MULTISCALE_STEPS = [f"s{i}_{n}" for i, n in enumerate(
    ["depths_in", "inverted_depths", "dilated_depths", "closed_depths", "blurred_depths", "combined_depths",
     "extended_depths", "blurred_depths", "inverted_depths", "depths_out"])]  # fmt: skip


@pytest.fixture(scope="module")
def scan() -> np.ndarray:
    return synthetic_sparse_depth(seed=0)


def test_published_defaults() -> None:
    assert dataclasses.asdict(FastOptions()) == {
        "max_depth": 100.0,
        "custom_kernel": "DIAMOND_KERNEL_5",
        "extrapolate": False,
        "blur_type": "bilateral",
    }
    assert dataclasses.asdict(MultiscaleOptions()) == {
        "max_depth": 100.0,
        "dilation_kernel_far": "CROSS_KERNEL_3",
        "dilation_kernel_med": "CROSS_KERNEL_5",
        "dilation_kernel_near": "CROSS_KERNEL_7",
        "extrapolate": False,
        "blur_type": "bilateral",
    }


def test_default_method_is_multiscale(scan: np.ndarray) -> None:
    np.testing.assert_array_equal(complete(scan), complete(scan, "multiscale"))
    assert not np.array_equal(complete(scan), complete(scan, "fast"))


@pytest.mark.parametrize("method", ["fast", "multiscale"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_input_is_never_modified(scan: np.ndarray, method: str, dtype: type) -> None:
    sparse = scan.astype(dtype)
    before = sparse.copy()
    complete(sparse, method, extrapolate=True)
    complete(sparse, method, return_intermediates=True, blur_type="gaussian")
    np.testing.assert_array_equal(sparse, before)


@pytest.mark.parametrize(
    ("method", "options", "error", "name"),
    [
        ("fast", {"dilation_kernel_far": "CROSS_KERNEL_3"}, TypeError, "dilation_kernel_far"),
        ("multiscale", {"custom_kernel": "DIAMOND_KERNEL_5"}, TypeError, "custom_kernel"),
        ("fast", {"maxdepth": 80.0}, TypeError, "maxdepth"),
        ("fast", {"custom_kernel": "DIAMOND_KERNEL_9"}, ValueError, "custom_kernel"),
        ("multiscale", {"dilation_kernel_near": "cross7"}, ValueError, "dilation_kernel_near"),
        ("fast", {"blur_type": "median"}, ValueError, "blur_type"),
        ("multiscale", {"max_depth": 0.0}, ValueError, "max_depth"),
        ("fast", {"max_depth": float("nan")}, ValueError, "max_depth"),
        ("fast", {"extrapolate": "yes"}, TypeError, "extrapolate"),
    ],
)
def test_bad_options_name_the_option(method: str, options: dict, error: type, name: str) -> None:
    with pytest.raises(error, match=name):
        complete(np.zeros((10, 10), np.float32), method, **options)


def test_unknown_method() -> None:
    with pytest.raises(ValueError, match="bilinear"):
        make_options("bilinear")


@pytest.mark.parametrize(
    ("sparse", "message"),
    [
        (np.zeros((4, 4, 1), np.float32), "shape"),
        (np.zeros((0, 4), np.float32), "shape"),
        (np.full((4, 4), np.nan, np.float32), "non-finite"),
        (-np.ones((4, 4), np.float32), "negative"),
        (np.zeros((4, 4), bool), "dtype"),
    ],
)
def test_bad_input_raises(sparse: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        complete(sparse, "fast")


@pytest.mark.parametrize(("method", "names"), [("fast", FAST_STEPS), ("multiscale", MULTISCALE_STEPS)])
def test_intermediates(scan: np.ndarray, method: str, names: list[str]) -> None:
    dense, steps = complete(scan, method, return_intermediates=True)
    assert list(steps) == names
    for name, step in steps.items():
        assert step.shape == scan.shape and step.dtype == np.float32, name
    np.testing.assert_array_equal(steps["s0_depths_in"], scan)
    np.testing.assert_array_equal(steps["s9_depths_out"], dense)
    np.testing.assert_array_equal(dense, complete(scan, method))  # recording changes nothing
    steps["s9_depths_out"][:] = -1  # the maps are copies
    assert dense.min() >= 0


@pytest.mark.parametrize("method", ["fast", "multiscale"])
@pytest.mark.parametrize("extrapolate", [False, True])
@pytest.mark.parametrize("blur_type", ["bilateral", "gaussian"])
def test_output_invariants(scan: np.ndarray, method: str, extrapolate: bool, blur_type: str) -> None:
    dense = complete(scan, method, extrapolate=extrapolate, blur_type=blur_type)
    assert dense.dtype == np.float32 and dense.shape == scan.shape
    assert np.isfinite(dense).all() and dense.min() >= 0
    assert dense.max() < 100.0  # max_depth
    if blur_type == "bilateral":
        # Fills, medians and the edge-preserving blur only pick or mix nearby depths. (The masked
        # gaussian mixes empty inverted pixels into object borders, pushing them towards max_depth,
        # as in the published code.)
        assert dense.max() <= scan.max() + 1e-3
    # Densifies: most of the image below the top return is filled.
    assert np.count_nonzero(dense) > 10 * np.count_nonzero(scan)
    # Measured pixels keep their depth (up to the median at object edges, a few per cent of them).
    measured = scan > 0
    rel = np.abs(dense[measured] - scan[measured]) / scan[measured]
    assert np.median(rel) < 0.005
    assert np.mean(rel < 0.05) > 0.9
    if extrapolate:
        assert np.count_nonzero(dense[0]) > 0.9 * scan.shape[1]  # the top row is filled


@pytest.mark.parametrize("method", ["fast", "multiscale"])
def test_constant_depth_is_reproduced(method: str) -> None:
    rng = np.random.default_rng(3)
    sparse = np.where(rng.random((60, 80)) < 0.1, 25.0, 0.0).astype(np.float32)
    dense = complete(sparse, method, extrapolate=True)
    np.testing.assert_allclose(dense, 25.0, atol=1e-3)


@pytest.mark.parametrize("method", ["fast", "multiscale"])
def test_empty_map_stays_empty(method: str) -> None:
    assert not complete(np.zeros((30, 40), np.float32), method, extrapolate=True).any()
