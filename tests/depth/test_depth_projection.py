"""Projection of rect-frame points into sparse depth maps: z-buffer, culling, rounding, round trip."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.depth import disparity_from_depth, project_points, project_to_depth_map
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import image_to_rect

# A simple pinhole: f = 100 px, principal point (20, 10), no translation (depth == z exactly).
P_SIMPLE = np.array([[100.0, 0.0, 20.0, 0.0], [0.0, 100.0, 10.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
SHAPE = (20, 40)


def _points_at(u: np.ndarray, v: np.ndarray, depth: np.ndarray, P: np.ndarray = P_SIMPLE) -> np.ndarray:
    x, y, z = image_to_rect(np.asarray(u, float), np.asarray(v, float), np.asarray(depth, float), P)
    return np.stack([x, y, z], axis=1)


@pytest.mark.parametrize("order", [[0, 1, 2], [2, 1, 0], [1, 2, 0]])
def test_nearest_point_wins_whatever_the_order(order: list[int]) -> None:
    pts = _points_at(np.array([5.0, 5.2, 4.9]), np.array([7.0, 6.8, 7.3]), np.array([20.0, 10.0, 30.0]))
    depth = project_to_depth_map(pts[order], P_SIMPLE, SHAPE)
    assert depth[7, 5] == pytest.approx(10.0)
    assert np.count_nonzero(depth) == 1


def test_counts_partition_the_points() -> None:
    pts = np.concatenate(
        [
            _points_at(np.array([5.0, 5.0, 30.0]), np.array([7.0, 7.0, 3.0]), np.array([8.0, 9.0, 5.0])),
            np.array([[0.0, 0.0, -5.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.05]]),  # behind / at min depth
            _points_at(np.array([-3.0, 100.0]), np.array([5.0, 5.0]), np.array([10.0, 10.0])),  # outside
        ]
    )
    depth, counts = project_points(pts, P_SIMPLE, SHAPE)
    assert (counts.n_points, counts.kept, counts.not_in_front, counts.outside, counts.occluded) == (8, 2, 3, 2, 1)
    assert np.count_nonzero(depth) == 2
    assert depth[7, 5] == pytest.approx(8.0) and depth[3, 30] == pytest.approx(5.0)


def test_points_at_or_behind_min_depth_are_dropped() -> None:
    # On the optical axis: pixel (10, 20). z = 0.1 is dropped (z <= 0.1), z = 0.11 kept.
    pts = np.array([[0.0, 0.0, 0.1], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
    assert not project_to_depth_map(pts, P_SIMPLE, SHAPE).any()
    kept = project_to_depth_map(np.array([[0.0, 0.0, 0.11]]), P_SIMPLE, SHAPE)
    assert kept[10, 20] == pytest.approx(0.11)
    # A larger min_depth drops more.
    assert not project_to_depth_map(np.array([[0.0, 0.0, 3.0]]), P_SIMPLE, SHAPE, min_depth=3.0).any()


@pytest.mark.parametrize(
    ("u", "v", "pixel"),
    [
        (-0.4, 0.0, (0, 0)),
        (-0.6, 0.0, None),  # rounds to column -1
        (39.49, 19.49, (19, 39)),
        (39.5, 0.0, None),  # rounds to column 40 == W
        (3.5, 2.5, (3, 4)),  # halves round up
        (0.0, 19.5, None),
    ],
)
def test_rounding_to_pixels_and_image_bounds(u: float, v: float, pixel: tuple[int, int] | None) -> None:
    depth = project_to_depth_map(_points_at(np.array([u]), np.array([v]), np.array([12.0])), P_SIMPLE, SHAPE)
    if pixel is None:
        assert not depth.any()
    else:
        assert np.flatnonzero(depth).tolist() == [pixel[0] * SHAPE[1] + pixel[1]]
        assert depth[pixel] == pytest.approx(12.0)


def test_round_trip_with_image_to_rect(kitti_calib: Calibration) -> None:
    # KITTI's P2 has a translation, so the homogeneous depth is z + P2[2, 3], not z.
    rng = np.random.default_rng(0)
    shape = (375, 1242)
    flat = rng.choice(shape[0] * shape[1], size=2000, replace=False)
    v, u = np.divmod(flat, shape[1])
    d = rng.uniform(1.0, 80.0, size=flat.size)
    pts = _points_at(u, v, d, kitti_calib.P2)
    depth = project_to_depth_map(pts, kitti_calib.P2, shape)
    assert depth.dtype == np.float32 and depth.shape == shape
    np.testing.assert_allclose(depth[v, u], d, rtol=1e-6)
    assert np.count_nonzero(depth) == flat.size
    assert np.allclose(pts[:, 2] + kitti_calib.P2[2, 3], d)


def test_empty_input_gives_empty_map() -> None:
    depth, counts = project_points(np.zeros((0, 4)), P_SIMPLE, SHAPE)
    assert depth.shape == SHAPE and not depth.any() and counts.n_points == 0


@pytest.mark.parametrize(
    ("points", "P", "shape", "message"),
    [
        (np.zeros((3, 2)), P_SIMPLE, SHAPE, "shape"),
        (np.array([[0.0, np.nan, 5.0]]), P_SIMPLE, SHAPE, "non-finite"),
        (np.zeros((3, 3)), np.eye(3), SHAPE, "projection"),
        (np.zeros((3, 3)), P_SIMPLE, (0, 5), "image_shape"),
    ],
)
def test_bad_input_raises(points: np.ndarray, P: np.ndarray, shape: tuple[int, int], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        project_to_depth_map(points, P, shape)


def test_negative_min_depth_raises() -> None:
    with pytest.raises(ValueError, match="min_depth"):
        project_to_depth_map(np.zeros((1, 3)), P_SIMPLE, SHAPE, min_depth=-1.0)


def test_disparity_from_depth_uses_p2_p3(kitti_calib: Calibration) -> None:
    f_u = kitti_calib.P2[0, 0]
    baseline = (kitti_calib.P2[0, 3] - kitti_calib.P3[0, 3]) / f_u  # about 0.537 m
    depth = np.array([[0.0, 10.0], [f_u * baseline / 20.0, -1.0]], dtype=np.float32)
    disp = disparity_from_depth(depth, kitti_calib)
    assert disp.dtype == np.float32
    np.testing.assert_allclose(disp, [[0.0, f_u * baseline / 10.0], [20.0, 0.0]], rtol=1e-5)


def test_synthetic_scan_looks_like_a_projected_hdl64_sweep() -> None:
    from pipeline.depth.synthetic_scan import KITTI_IMAGE_SHAPE, KITTI_LIKE_P2, synthetic_scan

    depth, counts = project_points(synthetic_scan(0), KITTI_LIKE_P2, KITTI_IMAGE_SHAPE)
    assert 0.02 < np.count_nonzero(depth) / depth.size < 0.08  # KITTI: about 4-6 % of the pixels
    assert counts.outside > 0  # beams below the image bottom
    assert counts.kept + counts.occluded + counts.outside + counts.not_in_front == counts.n_points
    assert depth.max() < 80.0
