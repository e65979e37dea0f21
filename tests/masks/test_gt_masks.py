"""GT mask projection: a hand-built scene where the answer is known pixel by pixel."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry.frames import rect_to_image
from pipeline.kitti.labels import Labels
from pipeline.masks.gt import (
    box_coverage,
    foreground_mask,
    inflate_boxes,
    project_instance_masks,
    summarize_coverage,
)

P2 = np.array([[100.0, 0, 50, 0], [0, 100, 40, 0], [0, 0, 1, 0]])


def _labels(rows: list[tuple[str, tuple[float, ...], tuple[float, ...]]]) -> Labels:
    """rows: (type, (h, w, l, x, y, z, ry), 2D box)."""
    return Labels(
        type=[r[0] for r in rows], truncated=np.zeros(len(rows)), occluded=np.zeros(len(rows)),
        alpha=np.zeros(len(rows)), bbox=[r[2] for r in rows], dimensions=[r[1][:3] for r in rows],
        location=[r[1][3:6] for r in rows], rotation_y=[r[1][6] for r in rows],
    )  # fmt: skip


def _wall_depth(z: float, shape: tuple[int, int] = (80, 100)) -> np.ndarray:
    return np.full(shape, z, np.float32)


def test_inflation_and_lift() -> None:
    labels = _labels([("Car", (1.5, 1.6, 4.0, 0.0, 1.6, 10.0, 0.0), (0, 0, 10, 10))])
    box = inflate_boxes(labels)[0]
    np.testing.assert_allclose(box[:3], [1.5 * 1.1 - 0.05, 1.6 * 1.25, 4.0 * 1.25])
    assert box[4] == pytest.approx(1.6 - 0.05)
    assert box[4] - box[0] == pytest.approx(1.6 - 1.5 * 1.1)  # the top is where inflation put it


def test_points_inside_box_and_2d_box_only() -> None:
    # A fronto-parallel surface at z = 10 m: the box (x in [-1, 1], y in [0, 1.5]) covers known pixels.
    labels = _labels([("Pedestrian", (1.5, 2.0, 0.2, 0.0, 1.5, 10.0, 0.0), (30, 20, 70, 55))])
    depth = _wall_depth(10.0)
    m = project_instance_masks(labels, depth, P2)
    assert m.type.tolist() == [3] and m.label_index.tolist() == [0]
    fg = m.instance == 1
    # Box spans x in [-0.1, 0.1] (l = 0.2 along x at ry = 0) -> u in [49, 51]; y in [-0.075.., 1.45] ...
    uu, vv = np.meshgrid(np.arange(100), np.arange(80))
    x = (uu - 50) * 10 / 100
    y = (vv - 40) * 10 / 100
    height = 1.5 * 1.05 - 0.05
    expected = (np.abs(x) <= 0.1) & (y <= 1.45) & (y >= 1.45 - height) & (uu >= 30) & (uu <= 70)
    expected &= (vv >= 20) & (vv <= 55)
    np.testing.assert_array_equal(fg, expected)


def test_nearer_object_wins_and_empty_depth() -> None:
    near = ("Car", (2.0, 2.0, 2.0, 0.0, 1.0, 10.0, 0.0), (0, 0, 99, 79))
    far = ("Car", (2.0, 2.0, 2.0, 0.0, 1.0, 10.5, 0.0), (0, 0, 99, 79))
    depth = _wall_depth(10.2)
    m = project_instance_masks(_labels([far, near]), depth, P2)
    # the near box (row 1) claims the contested pixels first; the far one gets none and has no instance
    assert m.label_index.tolist() == [1]
    assert (m.instance == 1).sum() > 0
    empty = project_instance_masks(_labels([near]), np.zeros((80, 100), np.float32), P2)
    assert empty.instance.max() == 0 and len(empty.type) == 0


def test_dontcare_skipped_and_foreground_groups() -> None:
    car = ("Car", (2.0, 2.0, 2.0, -1.5, 1.0, 10.0, 0.0), (0, 0, 49, 79))
    ped = ("Pedestrian", (2.0, 1.0, 1.0, 1.5, 1.0, 10.0, 0.0), (50, 0, 99, 79))
    dc = ("DontCare", (-1, -1, -1, -1000, -1000, -1000, -10), (0, 0, 99, 79))
    m = project_instance_masks(_labels([car, dc, ped]), _wall_depth(10.0), P2)
    assert sorted(m.label_index.tolist()) == [0, 2]
    fg_car = foreground_mask(m.instance, m.type, ["Car"])
    fg_people = foreground_mask(m.instance, m.type, ["Pedestrian", "Cyclist"])
    assert fg_car.any() and fg_people.any() and not (fg_car & fg_people).any()
    assert fg_car[:, 50:].sum() == 0


def test_coverage_of_a_box_filling_its_2d_box() -> None:
    box = (1.0, 1.0, 1.0, 0.0, 0.5, 10.0, 0.0)
    corners_uv, _ = rect_to_image(np.array([[-0.5, -0.5, 10.0], [0.5, 0.5, 10.0]]), P2)
    bbox = (*corners_uv[0], *corners_uv[1])
    labels = _labels([("Car", box, bbox)])
    m = project_instance_masks(labels, _wall_depth(10.0), P2)
    records = box_coverage(m, labels)
    # 11 pixel rows (y = -0.5 .. 0.5 at 0.1 m per row); the 5 cm lift drops the bottom row (y = 0.5)
    assert records[0][0] == "Car" and records[0][2] == 10 / 11
    summary = summarize_coverage(records)
    assert summary["Car"]["0-20m"] == {"mean_coverage": 10 / 11, "objects": 1}
    assert summary["Car"]["40m+"]["objects"] == 0


def test_right_view_boxes_and_merged_table() -> None:
    from pipeline.geometry.calibration import Calibration
    from pipeline.masks.gt import InstanceMasks, merge_views, right_view_labels

    p3 = P2.copy()
    p3[0, 3] = -100.0 * 0.5  # baseline 0.5 m
    eye = np.hstack([np.eye(3), np.zeros((3, 1))])
    calib = Calibration(P0=P2, P1=p3, P2=P2, P3=p3, R0_rect=np.eye(3), Tr_velo_to_cam=eye, Tr_imu_to_velo=eye)
    labels = _labels([("Car", (1.0, 1.0, 1.0, 0.0, 0.5, 10.0, 0.0), (40, 30, 60, 50))])
    shifted = right_view_labels(labels, calib)
    np.testing.assert_allclose(shifted.bbox[0], [35, 30, 55, 50])  # d = 100 * 0.5 / 10 = 5 px
    assert labels.bbox[0, 0] == 40  # the input is unchanged

    left = InstanceMasks(np.array([[1, 0]], np.uint16), np.array([0], np.uint8), np.array([4], np.int32),
                         np.ones(1, np.float32))  # fmt: skip
    right = InstanceMasks(np.array([[2, 1]], np.uint16), np.array([3, 0], np.uint8), np.array([7, 4], np.int32),
                          np.ones(2, np.float32))  # fmt: skip
    merged, right_ids = merge_views(left, right)
    assert merged.label_index.tolist() == [4, 7] and merged.type.tolist() == [0, 3]
    # right id 2 is object 4 (merged id 1); right id 1 is the right-only object 7 (appended: merged id 2)
    assert right_ids.tolist() == [[1, 2]]
