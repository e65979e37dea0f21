"""Box conventions: corners, point-in-box, alpha, camera <-> LiDAR boxes."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry.boxes import (
    alpha_from_ry,
    bev_corners,
    camera_to_lidar_boxes,
    check_boxes,
    corners_3d,
    lidar_to_camera_boxes,
    points_in_boxes,
    ry_from_alpha,
)
from pipeline.geometry.calibration import Calibration


def test_axis_aligned_corners() -> None:
    # ry = 0: length along +x. Box 2 m tall, 1 m wide, 4 m long, bottom centre at (0, 1, 10).
    c = corners_3d(np.array([[2.0, 1.0, 4.0, 0.0, 1.0, 10.0, 0.0]]))[0]
    np.testing.assert_allclose(c[0], [2.0, 1.0, 10.5])
    np.testing.assert_allclose(c[2], [-2.0, 1.0, 9.5])
    np.testing.assert_allclose(c[4], [2.0, -1.0, 10.5])
    assert c[:4, 1].tolist() == [1.0] * 4 and c[4:, 1].tolist() == [-1.0] * 4


def test_rotation_direction() -> None:
    # ry = -pi/2 points the length along +z (away from the camera), as in KITTI.
    bev = bev_corners(np.array([[1.0, 2.0, 4.0, 0.0, 0.0, 0.0, -np.pi / 2]]))[0]
    front = bev[[0, 1]].mean(axis=0)
    np.testing.assert_allclose(front, [0.0, 2.0], atol=1e-12)


def test_points_in_boxes() -> None:
    boxes = np.array([[2.0, 1.0, 4.0, 0.0, 1.0, 10.0, 0.0], [1.0, 1.0, 1.0, 5.0, 1.0, 5.0, 0.3]])
    pts = np.array([[0.0, 0.0, 10.0], [1.9, 0.5, 10.4], [2.1, 0.5, 10.0], [0.0, 1.01, 10.0], [5.0, 0.5, 5.0]])
    inside = points_in_boxes(pts, boxes)
    assert inside.shape == (5, 2)
    assert inside[:, 0].tolist() == [True, True, False, False, False]
    assert inside[:, 1].tolist() == [False, False, False, False, True]


def test_alpha_round_trip() -> None:
    ry = np.array([0.1, -1.5, 3.0])
    x, z = np.array([1.0, -5.0, 3.0]), np.array([10.0, 20.0, 4.0])
    alpha = alpha_from_ry(ry, x, z)
    assert alpha[0] == pytest.approx(0.1 - np.arctan2(1.0, 10.0))
    np.testing.assert_allclose(ry_from_alpha(alpha, x, z), ry)


def test_lidar_box_round_trip(kitti_calib: Calibration) -> None:
    cam = np.array([[1.5, 1.6, 3.9, 2.0, 1.7, 15.0, 0.4], [1.8, 0.6, 0.8, -3.0, 1.6, 8.0, -2.0]])
    lidar = camera_to_lidar_boxes(cam, kitti_calib)
    # LiDAR heading 0 = along +x_velo (forward) = camera ry of -pi/2.
    assert camera_to_lidar_boxes(np.array([[1, 1, 1, 0, 0, 10, -np.pi / 2]]), kitti_calib)[0, 6] == pytest.approx(0)
    assert lidar[0, 2] > -1.75 + 0.6  # gravity centre is higher than the bottom
    np.testing.assert_allclose(lidar_to_camera_boxes(lidar, kitti_calib), cam, atol=1e-9)


def test_bad_boxes() -> None:
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        check_boxes(np.zeros((2, 6)))
    with pytest.raises(ValueError, match="negative"):
        check_boxes(np.array([[-1.0, 1, 1, 0, 0, 0, 0]]))


def _pinhole(f: float = 100.0, cu: float = 50.0, cv: float = 40.0) -> Calibration:
    p2 = np.array([[f, 0.0, cu, 0.0], [0.0, f, cv, 0.0], [0.0, 0.0, 1.0, 0.0]])
    eye34 = np.hstack([np.eye(3), np.zeros((3, 1))])
    return Calibration(P0=p2, P1=p2, P2=p2, P3=p2, R0_rect=np.eye(3), Tr_velo_to_cam=eye34, Tr_imu_to_velo=eye34)


def test_image_boxes_by_hand_and_clipping() -> None:
    # f = 100 px, principal point (50, 40), image 100 x 80 (W x H). A 2 x 2 x 2 m box, bottom centre
    # (0, 1, 10), ry = 0: x in [-1, 1], y in [-1, 1], z in [9, 11]. The nearest face (z = 9) bounds it:
    # u = 50 + 100 * (+-1) / 9, v = 40 + 100 * (+-1) / 9.
    from pipeline.geometry.boxes import image_boxes, inside_image

    calib = _pinhole()
    boxes = np.array([[2.0, 2.0, 2.0, 0.0, 1.0, 10.0, 0.0],    # in view
                      [2.0, 2.0, 2.0, 4.0, 1.0, 10.0, 0.0],    # right edge beyond W - 1: clipped
                      [2.0, 2.0, 2.0, 30.0, 1.0, 10.0, 0.0]])  # wholly right of the image  # fmt: skip
    bb = image_boxes(boxes, calib, (80, 100))
    np.testing.assert_allclose(bb[0], [50 - 100 / 9, 40 - 100 / 9, 50 + 100 / 9, 40 + 100 / 9], rtol=1e-6)
    np.testing.assert_allclose(bb[1], [50 + 100 * 3 / 11, 40 - 100 / 9, 99.0, 40 + 100 / 9], rtol=1e-6)
    np.testing.assert_allclose(bb[2, [0, 2]], [99.0, 99.0])
    assert inside_image(bb).tolist() == [True, True, False]
    assert image_boxes(np.zeros((0, 7)), calib, (80, 100)).shape == (0, 4)
