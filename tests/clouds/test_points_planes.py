"""Eq. 1 back-projection (reference and fused kernel) and the RANSAC ground plane, on hand-computable cases."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.clouds import kernels
from pipeline.geometry.frames import image_to_rect, rect_to_image, stereo_baseline
from pipeline.geometry.planes import (
    _ransac,
    fit_plane_lsq,
    nominal_plane,
    normalize_plane,
    plane_angle_deg,
    plane_distance,
    plane_height_error,
    ransac_plane,
    ransac_plane_reference,
    ransac_triples,
)
from pipeline.geometry.points import disparity_to_points, in_scope
from pipeline.kitti.calib import Calibration


def test_eq1_by_hand() -> None:
    # f_u = f_v = 100, c = (50, 40), no P2 offset, baseline 0.5 m: d = 10 px -> z = 5 m
    P2 = np.array([[100.0, 0, 50, 0], [0, 100, 40, 0], [0, 0, 1, 0]])
    disp = np.zeros((60, 80), np.float32)
    disp[45, 70] = 10.0
    disp[10, 10] = 0.5  # below min_disparity
    disp[20, 20] = 1.2  # z = 41.7 m > max_depth
    pts, pix = disparity_to_points(disp, P2, 0.5, min_disparity=1.0, max_depth=40.0)
    np.testing.assert_allclose(pts, [[(70 - 50) * 5 / 100, (45 - 40) * 5 / 100, 5.0]], rtol=1e-6)
    assert pix.tolist() == [45 * 80 + 70]


def test_p2_offset_is_removed(kitti_calib: Calibration) -> None:
    """A rect-frame point projected with P2 and given its true disparity comes back where it was."""
    P2 = kitti_calib.P2
    b = stereo_baseline(kitti_calib)
    point = np.array([[3.0, 1.2, 17.0]])
    uv, depth = rect_to_image(point, P2)
    u, v = np.round(uv[0]).astype(int)
    disp = np.zeros((375, 1242), np.float32)
    disp[v, u] = P2[0, 0] * b / depth[0]
    pts, _ = disparity_to_points(disp, P2, b, 1.0, 80.0)
    x, y, z = image_to_rect(float(u), float(v), depth[0], P2)
    np.testing.assert_allclose(pts[0], [x, y, z], rtol=1e-5)
    # at the rounded pixel the point is within a pixel's footprint of the original
    assert abs(pts[0, 0] - 3.0) < 17.0 / P2[0, 0] and abs(pts[0, 2] - 17.0) < 1e-3


def test_fused_kernel_equals_the_reference(kitti_calib: Calibration) -> None:
    rng = np.random.default_rng(0)
    P2 = kitti_calib.P2
    b = stereo_baseline(kitti_calib)
    disp = rng.uniform(-2, 60, (40, 90)).astype(np.float32)
    disp[rng.random(disp.shape) < 0.2] = 0
    disp[0, 0] = np.nan
    conf = rng.uniform(-0.1, 1.1, disp.shape).astype(np.float32)
    instance = rng.integers(0, 4, disp.shape).astype(np.uint16)
    lookup = np.array([False, True, False, True])  # ids 1 and 3 are of the group's classes
    fg = lookup[instance]
    top = 10
    region = (instance == 0) & (np.arange(disp.shape[0])[:, None] >= top)
    scope = np.array([-1e9, 1e9, -1e9, 1e9, -1e9, 1e9])
    none = np.zeros((1, 1), bool)

    def run(scope: np.ndarray, road: np.ndarray = none) -> tuple[np.ndarray, np.ndarray]:
        return kernels.stereo_points(disp, conf, instance, lookup, road, top, P2, b, 1.0, 80.0, scope,
                                     nominal_plane(1.65), 1e9, 1e9)  # fmt: skip

    vals, cls = run(scope)
    ref, pix = disparity_to_points(np.nan_to_num(disp), P2, b, 1.0, 80.0)
    np.testing.assert_allclose(vals[:, :3], ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(vals[:, 3], np.clip(conf.ravel()[pix], 0, 1))
    want = np.where(fg.ravel()[pix], kernels.FG, np.where(region.ravel()[pix], kernels.FIT, kernels.BG))
    np.testing.assert_array_equal(cls, want)
    # the area scope drops exactly what in_scope says
    tight = np.array([-5.0, 5.0, -1.0, 3.0, 0.0, 30.0])
    vals2, _ = run(tight)
    np.testing.assert_allclose(vals2[:, :3], ref[in_scope(ref, (-5, 5), (-1, 3), (0, 30))], rtol=1e-5, atol=1e-5)
    # with a road map, the region is the map
    road = rng.random(disp.shape) < 0.5
    _, cls3 = run(scope, road)
    want3 = np.where(fg.ravel()[pix], kernels.FG, np.where(road.ravel()[pix], kernels.FIT, kernels.BG))
    np.testing.assert_array_equal(cls3, want3)


def test_plane_helpers() -> None:
    assert normalize_plane(np.array([0, 2.0, 0, -3.0])).tolist() == [0, -1, 0, 1.5]
    with pytest.raises(ValueError, match="zero"):
        normalize_plane(np.zeros(4))
    flat = nominal_plane(1.65)
    tilted = normalize_plane(np.array([0, -np.cos(np.radians(3)), np.sin(np.radians(3)), 1.7]))
    assert plane_angle_deg(flat, tilted) == pytest.approx(3.0)
    assert plane_height_error(flat, tilted) == pytest.approx(0.05)
    assert plane_distance(np.array([[0.0, 0.0, 0.0], [0.0, 1.65, 9.0]]), flat).tolist() == [1.65, 0.0]
    pts = np.array([[0, 1.5, 0], [1, 1.5, 0], [0, 1.5, 1], [1, 1.5, 1]], float)
    np.testing.assert_allclose(fit_plane_lsq(pts), [0, -1, 0, 1.5], atol=1e-12)


def _ground(rng: np.random.Generator, n: int, outliers: int) -> tuple[np.ndarray, np.ndarray]:
    plane = normalize_plane(np.array([0.02, -1.0, 0.03, 1.6]))
    x, z = rng.uniform(-15, 15, n), rng.uniform(3, 40, n)
    y = -(plane[0] * x + plane[2] * z + plane[3]) / plane[1] + rng.normal(0, 0.02, n)
    pts = np.column_stack([x, y, z])
    junk = np.column_stack([rng.uniform(-15, 15, outliers), rng.uniform(-2, 1.5, outliers), rng.uniform(3, 40, outliers)])
    return np.vstack([pts, junk]), plane


def test_ransac_recovers_a_plane_among_outliers() -> None:
    pts, truth = _ground(np.random.default_rng(1), 600, 400)
    plane, inliers = ransac_plane(pts, threshold=0.08, iterations=100, seed=3)
    assert plane_angle_deg(plane, truth) < 0.3 and plane_height_error(plane, truth) < 0.03
    assert 550 <= inliers <= 700 and plane[1] < 0
    again, _ = ransac_plane(pts, threshold=0.08, iterations=100, seed=3)
    assert again.tolist() == plane.tolist()  # seeded: reproducible


def test_ransac_kernel_equals_the_reference() -> None:
    pts, _ = _ground(np.random.default_rng(2), 200, 100)
    p32 = pts.astype(np.float32)
    best, count = _ransac(p32, 0.1, 30, 7)
    ref, ref_count = ransac_plane_reference(p32.astype(np.float64), 0.1, ransac_triples(len(pts), 30, 7))
    assert count == ref_count
    np.testing.assert_allclose(best, ref, atol=1e-5)


def test_ransac_on_too_few_points() -> None:
    plane, inliers = ransac_plane(np.zeros((2, 3)), 0.1, 10)
    assert inliers == 0 and not plane.any()
