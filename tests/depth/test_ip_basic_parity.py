"""Parity of the IP-Basic implementation with the published algorithm, step for step.

``reference_fast`` / ``reference_multiscale`` below restate the published ``fill_in_fast`` and
``fill_in_multiscale`` as plainly as possible: boolean-index assignments and per-column Python loops,
exactly the operations and thresholds of the published steps. The library's vectorised version must
reproduce the published return value bit for bit (kept as its ``s8_inverted_depths`` step) and every
intermediate map, and differ in its final output only by zeroing what the published code leaves
un-inverted.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from pipeline.depth import complete
from pipeline.depth.kernels import get_kernel
from pipeline.depth.synthetic_scan import synthetic_sparse_depth

T = 0.1  # the published validity threshold


def reference_fast(depth, max_depth=100.0, custom_kernel="DIAMOND_KERNEL_5", extrapolate=False,
                   blur_type="bilateral"):  # fmt: skip
    d = np.float32(depth).copy()
    sel = d > T
    d[sel] = max_depth - d[sel]
    d = cv2.dilate(d, get_kernel(custom_kernel))
    d = cv2.morphologyEx(d, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    holes = d < T
    d[holes] = cv2.dilate(d, np.ones((7, 7), np.uint8))[holes]
    if extrapolate:
        tops = np.argmax(d > T, axis=0)
        values = d[tops, range(d.shape[1])]
        for c in range(d.shape[1]):
            d[0 : tops[c], c] = values[c]
        holes = d < T
        d[holes] = cv2.dilate(d, np.ones((31, 31), np.uint8))[holes]
    d = cv2.medianBlur(d, 5)
    if blur_type == "bilateral":
        d = cv2.bilateralFilter(d, 5, 1.5, 2.0)
    elif blur_type == "gaussian":
        sel = d > T
        d[sel] = cv2.GaussianBlur(d, (5, 5), 0)[sel]
    sel = d > T
    d[sel] = max_depth - d[sel]
    return d


def reference_multiscale(depth, max_depth=100.0, dilation_kernel_far="CROSS_KERNEL_3",
                         dilation_kernel_med="CROSS_KERNEL_5", dilation_kernel_near="CROSS_KERNEL_7",
                         extrapolate=False, blur_type="bilateral"):  # fmt: skip
    steps = {}
    z = np.float32(depth)
    near, med, far = (z > T) & (z <= 15.0), (z > 15.0) & (z <= 30.0), z > 30.0
    inv = z.copy()
    sel = inv > T
    inv[sel] = max_depth - inv[sel]
    steps["s1_inverted_depths"] = inv
    dil_far = cv2.dilate(np.multiply(inv, far), get_kernel(dilation_kernel_far))
    dil_med = cv2.dilate(np.multiply(inv, med), get_kernel(dilation_kernel_med))
    dil_near = cv2.dilate(np.multiply(inv, near), get_kernel(dilation_kernel_near))
    s2 = inv.copy()
    for dil in (dil_far, dil_med, dil_near):
        s2[dil > T] = dil[dil > T]
    steps["s2_dilated_depths"] = s2
    s3 = cv2.morphologyEx(s2, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    steps["s3_closed_depths"] = s3
    s4 = s3.copy()
    s4[s3 > T] = cv2.medianBlur(s3, 5)[s3 > T]
    steps["s4_blurred_depths"] = s4
    below_top = np.ones(z.shape, dtype=bool)
    for c in range(s4.shape[1]):
        below_top[0 : np.argmax(s4[:, c] > T), c] = False
    holes = ~(s4 > T) & below_top
    s5 = s4.copy()
    s5[holes] = cv2.dilate(s4, np.ones((9, 9), np.uint8))[holes]
    steps["s5_combined_depths"] = s5
    s6 = s5.copy()
    below_top = np.ones(z.shape, dtype=bool)
    tops = np.argmax(s5 > T, axis=0)
    values = s5[tops, range(s5.shape[1])]
    for c in range(s5.shape[1]):
        if extrapolate:
            s6[0 : tops[c], c] = values[c]
        else:
            below_top[0 : tops[c], c] = False
    steps["s6_extended_depths"] = s6
    s7 = s6.copy()
    for _ in range(6):
        holes = (s7 < T) & below_top
        s7[holes] = cv2.dilate(s7, np.ones((5, 5), np.uint8))[holes]
    blurred = cv2.medianBlur(s7, 5)
    sel = (s7 > T) & below_top
    s7[sel] = blurred[sel]
    if blur_type == "gaussian":
        blurred = cv2.GaussianBlur(s7, (5, 5), 0)
        sel = (s7 > T) & below_top
        s7[sel] = blurred[sel]
    elif blur_type == "bilateral":
        s7[sel] = cv2.bilateralFilter(s7, 5, 0.5, 2.0)[sel]
    steps["s7_blurred_depths"] = s7
    s8 = s7.copy()
    s8[s8 > T] = max_depth - s8[s8 > T]
    steps["s8_inverted_depths"] = s8
    return s8, steps


@pytest.fixture(scope="module")
def scans() -> list[np.ndarray]:
    a = synthetic_sparse_depth(seed=1)
    # A second scan with the inversion's edge cases: returns at >= max_depth - 0.1 and beyond max_depth,
    # values in (0, 0.1] (not valid, yet present) and exact bin edges.
    b = synthetic_sparse_depth(seed=2)
    far = np.flatnonzero(b > 40.0)
    b.ravel()[far[0:400:4]] = 99.95
    b.ravel()[far[1:400:4]] = 130.0
    b.ravel()[far[2:400:4]] = 0.05
    b.ravel()[far[3:400:8]] = 15.0
    b.ravel()[far[7:400:8]] = 30.0
    return [a, b]


def _check_final(ours: np.ndarray, published: np.ndarray) -> None:
    inverted = published > T  # pixels the published code turned back into depths
    np.testing.assert_array_equal(ours[inverted], published[inverted])
    assert not ours[~inverted].any()


FLAGS = list(itertools.product([False, True], ["bilateral", "gaussian", "none"]))


@pytest.mark.parametrize(("extrapolate", "blur_type"), FLAGS)
@pytest.mark.parametrize("custom_kernel", ["DIAMOND_KERNEL_5", "FULL_KERNEL_3"])
def test_fast_matches_published(scans, extrapolate: bool, blur_type: str, custom_kernel: str) -> None:
    opts = {"extrapolate": extrapolate, "blur_type": blur_type, "custom_kernel": custom_kernel}
    for scan in scans:
        published = reference_fast(scan, **opts)
        ours, steps = complete(scan, "fast", return_intermediates=True, **opts)
        np.testing.assert_array_equal(steps["s8_inverted_depths"], published)
        np.testing.assert_array_equal(steps["s9_depths_out"], ours)
        _check_final(ours, published)


@pytest.mark.parametrize(("extrapolate", "blur_type"), FLAGS)
def test_multiscale_matches_published(scans, extrapolate: bool, blur_type: str) -> None:
    opts = {"extrapolate": extrapolate, "blur_type": blur_type}
    for scan in scans:
        published, ref_steps = reference_multiscale(scan, **opts)
        ours, steps = complete(scan, "multiscale", return_intermediates=True, **opts)
        for name, ref_map in ref_steps.items():
            np.testing.assert_array_equal(steps[name], ref_map, err_msg=name)
        _check_final(ours, published)


def test_multiscale_matches_published_with_other_kernels_and_max_depth(scans) -> None:
    opts = {
        "max_depth": 80.0,
        "dilation_kernel_far": "FULL_KERNEL_3",
        "dilation_kernel_med": "DIAMOND_KERNEL_5",
        "dilation_kernel_near": "DIAMOND_KERNEL_7",
    }
    for scan in scans:
        published, _ = reference_multiscale(scan, **opts)
        _check_final(complete(scan, "multiscale", **opts), published)


def test_fast_matches_published_with_other_max_depth(scans) -> None:
    for scan in scans:
        _check_final(complete(scan, "fast", max_depth=85.5), reference_fast(scan, max_depth=85.5))


def test_edge_cases_really_differ_from_published_only_where_documented(scans) -> None:
    # The published code returns un-inverted values (not depths) at some pixels of the edge-case scan.
    published = reference_fast(scans[1])
    residue = (published != 0) & ~(published > T)
    assert residue.any()
    assert not complete(scans[1], "fast")[residue].any()


def test_the_rows_above_the_lidar_are_skipped_on_the_scans(scans) -> None:
    # The parity tests above only prove the row cropping exact if it happens on their inputs.
    from pipeline.depth.ip_basic import _crop_start

    for scan in scans:
        first_row = int(np.argmax(scan.any(axis=1)))
        assert first_row > 100
        assert 0 < _crop_start(scan, 3 + 26, 4) < first_row


def _random_sparse(rng: np.random.Generator, empty_rows: int, density: float, shape=(90, 160)) -> np.ndarray:
    depth = rng.uniform(0.5, 130.0, shape) * (rng.random(shape) < density)
    depth[rng.random(shape) < 0.003] = 0.05  # below the validity threshold
    depth[:empty_rows] = 0.0
    return depth.astype(np.float32)


@pytest.mark.parametrize("density", [0.06, 1.0])  # 1.0: a dense band grows upwards the most
@pytest.mark.parametrize("empty_rows", [0, 1, 12, 30, 45, 80, 89])
def test_parity_on_random_maps_with_empty_tops(empty_rows: int, density: float) -> None:
    rng = np.random.default_rng(empty_rows)
    sparse = _random_sparse(rng, empty_rows, density)
    for kernel, blur in itertools.product(["DIAMOND_KERNEL_5", "FULL_KERNEL_31"], ["bilateral", "gaussian"]):
        _check_final(complete(sparse, "fast", custom_kernel=kernel, blur_type=blur),
                     reference_fast(sparse, custom_kernel=kernel, blur_type=blur))  # fmt: skip
    for near, blur in itertools.product(["CROSS_KERNEL_7", "FULL_KERNEL_31"], ["bilateral", "gaussian"]):
        published, _ = reference_multiscale(sparse, dilation_kernel_near=near, blur_type=blur)
        _check_final(complete(sparse, "multiscale", dilation_kernel_near=near, blur_type=blur), published)
