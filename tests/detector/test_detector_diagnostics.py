"""Recall of GT boxes by candidate boxes, hand-computed."""

from __future__ import annotations

import numpy as np

from pipeline.detector.diagnostics import RecallCounter


def test_recall_by_hand() -> None:
    car = np.array([1.5, 1.6, 4.0, 0.0, 1.6, 20.0, 0.0])  # length 4 m along x
    half = car.copy()
    half[3] += 1.0  # shifted 1 m along the length: overlap 3 / 4 of each, IoU 3 / 5
    far = car.copy()
    far[5] += 10.0
    r = RecallCounter((0.5, 0.7))
    r.add(np.stack([car, far]), np.stack([half, car]))  # car: best IoU 1 (itself); far: none
    r.add(car[None], half[None])  # IoU 0.6: counts at 0.5, not at 0.7
    r.add(np.zeros((0, 7)), car[None])  # a frame without GT adds nothing
    r.add(car[None], np.zeros((0, 7)))  # a frame without candidates misses its GT
    out = r.result()
    assert out["gt"] == 4
    assert out["recall_0.5"] == 2 / 4 and out["recall_0.7"] == 1 / 4
    np.testing.assert_allclose(out["mean_best_iou"], (1.0 + 0.0 + 0.6 + 0.0) / 4)


def test_no_gt_gives_none() -> None:
    assert RecallCounter().result() == {"gt": 0, "recall_0.5": None, "recall_0.7": None, "mean_best_iou": None}
