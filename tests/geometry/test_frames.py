"""Frame transforms: hand-computable cases, round trips, and the stereo relation d = f_u b / z."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.geometry.boxes import corners_3d
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import (
    depth_map_to_points,
    depth_to_disparity,
    disparity_to_depth,
    image_to_rect,
    rect_to_image,
    rect_to_velo,
    stereo_baseline,
    velo_to_rect,
)


def simple_calib() -> Calibration:
    """Ideal rig: f = 100 px, c = (50, 20), baseline 0.5 m, velo axes x fwd / y left / z up, 1 m above."""
    k = np.array([[100.0, 0, 50], [0, 100, 20], [0, 0, 1]])
    p2 = np.hstack([k, np.zeros((3, 1))])
    p3 = np.hstack([k, np.array([[-50.0], [0], [0]])])
    tr = np.array([[0.0, -1, 0, 0], [0, 0, -1, 1.0], [1, 0, 0, 0]])
    eye34 = np.hstack([np.eye(3), np.zeros((3, 1))])
    return Calibration(P0=p2, P1=p3, P2=p2, P3=p3, R0_rect=np.eye(3), Tr_velo_to_cam=tr, Tr_imu_to_velo=eye34)


def test_hand_computed_projection() -> None:
    calib = simple_calib()
    # 10 m ahead, 2 m left, 0 m up in the velo frame -> rect (x=-2, y=1, z=10) (velo sits 1 m above the cameras)
    rect = velo_to_rect(np.array([[10.0, 2.0, 0.0]]), calib)
    np.testing.assert_allclose(rect, [[-2.0, 1.0, 10.0]])
    uv, depth = rect_to_image(rect, calib.P2)
    np.testing.assert_allclose(uv, [[50 - 20, 20 + 10]])
    np.testing.assert_allclose(depth, [10.0])
    uv3, _ = rect_to_image(rect, calib.P3)
    assert uv[0, 0] - uv3[0, 0] == pytest.approx(100 * 0.5 / 10)  # disparity f b / z
    assert stereo_baseline(calib) == pytest.approx(0.5)


def test_round_trips_on_kitti_calib(kitti_calib: Calibration) -> None:
    rng = np.random.default_rng(0)
    velo = np.column_stack([rng.uniform(2, 60, 200), rng.uniform(-20, 20, 200), rng.uniform(-2, 1, 200)])
    rect = velo_to_rect(velo, kitti_calib)
    np.testing.assert_allclose(rect_to_velo(rect, kitti_calib), velo, atol=1e-9)
    uv, depth = rect_to_image(rect, kitti_calib.P2)
    x, y, z = image_to_rect(uv[:, 0], uv[:, 1], depth, kitti_calib.P2)
    np.testing.assert_allclose(np.column_stack([x, y, z]), rect, atol=1e-9)
    # KITTI's P2/P3 are a rectified pair: the row coordinate is (almost) the same and the column shift is
    # f_u * b / depth up to the small P[2, 3] difference of the two cameras (a fraction of a pixel).
    uv3, _ = rect_to_image(rect, kitti_calib.P3)
    visible = (uv[:, 0] >= 0) & (uv[:, 0] < 1242) & (uv[:, 1] >= 0) & (uv[:, 1] < 375)
    assert visible.sum() > 20
    disparity = (uv[:, 0] - uv3[:, 0])[visible]
    expected = kitti_calib.P2[0, 0] * stereo_baseline(kitti_calib) / depth[visible]
    np.testing.assert_allclose(disparity, expected, rtol=4e-3, atol=0.2)  # P2[2,3] != P3[2,3]


def test_image_to_rect_works_on_torch(kitti_calib: Calibration) -> None:
    u = torch.tensor([[100.0, 600.0]], dtype=torch.float64)
    v = torch.tensor([[50.0, 200.0]], dtype=torch.float64)
    d = torch.tensor([[5.0, 40.0]], dtype=torch.float64)
    x, y, z = image_to_rect(u, v, d, kitti_calib.P2)
    xn, yn, zn = image_to_rect(u.numpy(), v.numpy(), d.numpy(), kitti_calib.P2)
    np.testing.assert_allclose(x.numpy(), xn)
    np.testing.assert_allclose(z.numpy(), zn)


def test_disparity_depth_invalid_zero() -> None:
    disp = np.array([0.0, -1.0, 10.0, 50.0], np.float32)
    depth = disparity_to_depth(disp, 700.0, 0.5)
    np.testing.assert_allclose(depth, [0, 0, 35.0, 7.0])
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth_to_disparity(depth, 700.0, 0.5), [0, 0, 10.0, 50.0], rtol=1e-6)
    t = disparity_to_depth(torch.tensor([0.0, 10.0]), 700.0, 0.5)
    assert t.tolist() == pytest.approx([0.0, 35.0])


def test_depth_map_to_points(kitti_calib: Calibration) -> None:
    depth = np.zeros((4, 5), np.float32)
    depth[2, 3] = 10.0
    pts, pix = depth_map_to_points(depth, kitti_calib.P2)
    assert pix.tolist() == [[2, 3]]
    uv, d = rect_to_image(pts.astype(np.float64), kitti_calib.P2)
    np.testing.assert_allclose(uv[0], [3, 2], atol=1e-4)
    assert d[0] == pytest.approx(10.0, abs=1e-5)


def test_published_label_projects_onto_its_2d_box(kitti_calib: Calibration) -> None:
    # KITTI training frame 000000: Pedestrian, 2D box (712.40, 143.00, 810.73, 307.92).
    box = np.array([[1.89, 0.48, 1.20, 1.84, 1.47, 8.41, 0.01]])
    uv, _ = rect_to_image(corners_3d(box)[0], kitti_calib.P2)
    projected = [uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()]
    np.testing.assert_allclose(projected, [712.40, 143.00, 810.73, 307.92], atol=12)
