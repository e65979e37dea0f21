"""Depth and disparity metrics on small arrays with hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.eval.depth import (
    DepthMetricAccumulator,
    abs_rel,
    d1,
    depth_metrics,
    epe,
    rmse,
    silog,
    silog_kitti_x100,
    valid_pixels,
)

ALL = np.ones(2, dtype=bool)


def test_depth_metrics_by_hand() -> None:
    pred, gt = np.array([2.0, 4.0]), np.array([1.0, 4.0])
    assert abs_rel(pred, gt, ALL) == pytest.approx(0.5)  # (1/1 + 0/4) / 2
    assert rmse(pred, gt, ALL) == pytest.approx(math.sqrt(0.5))  # sqrt((1 + 0) / 2)
    # d = [ln 2, 0]: mean(d^2) - mean(d)^2 = ln2^2 / 2 - ln2^2 / 4
    assert silog(pred, gt, ALL) == pytest.approx(math.log(2) / 2)
    assert silog_kitti_x100(pred, gt, ALL) == pytest.approx(50 * math.log(2))


def test_silog_is_scale_invariant_and_absrel_is_not() -> None:
    gt = np.array([3.0, 7.0, 12.0, 40.0])
    mask = np.ones(4, dtype=bool)
    assert silog(2.5 * gt, gt, mask) == pytest.approx(0.0, abs=1e-7)  # never NaN from rounding
    assert abs_rel(2.5 * gt, gt, mask) == pytest.approx(1.5)


def test_mask_selects_pixels() -> None:
    pred, gt = np.array([[2.0, 9.0], [4.0, 1.0]]), np.array([[1.0, 3.0], [4.0, 5.0]])
    mask = np.array([[True, False], [True, False]])
    assert abs_rel(pred, gt, mask) == pytest.approx(0.5)


def test_disparity_metrics_by_hand() -> None:
    gt = np.array([10.0, 100.0, 50.0, 40.0])
    pred = np.array([14.0, 104.0, 52.0, 43.0])  # errors 4, 4, 2, 3
    mask = np.ones(4, dtype=bool)
    assert epe(pred, gt, mask) == pytest.approx(13 / 4)
    # 4 > 3 and 4 > 0.5: outlier; 4 < 5 % of 100; 2 < 3; 3 is not > 3 (strict).
    assert d1(pred, gt, mask) == pytest.approx(1 / 4)
    assert d1(pred, gt, mask, abs_px=1.0, rel=0.01) == pytest.approx(1.0)


def test_unscorable_pixels_in_a_mask_raise() -> None:
    with pytest.raises(ValueError, match="1 pixels with gt <= 0 and 0"):
        abs_rel(np.array([1.0, 2.0]), np.array([0.0, 2.0]), ALL)
    with pytest.raises(ValueError, match="0 pixels with gt <= 0 and 1"):
        rmse(np.array([np.nan, 2.0]), np.array([1.0, 2.0]), ALL)


def test_empty_mask_gives_nan() -> None:
    none = np.zeros(2, dtype=bool)
    for f in (abs_rel, silog, silog_kitti_x100, rmse, epe, d1):
        assert math.isnan(f(np.ones(2), np.ones(2), none))


def test_valid_pixels_counts() -> None:
    pred = np.array([1.0, 0.0, -1.0, np.inf, 2.0, 3.0])
    gt = np.array([1.0, 1.0, 1.0, 1.0, 0.0, np.nan])
    valid, n_no_gt, n_bad = valid_pixels(pred, gt)
    assert valid.tolist() == [True, False, False, False, False, False]
    assert (n_no_gt, n_bad) == (2, 3)
    with pytest.raises(ValueError, match="shape"):
        valid_pixels(pred, gt[:3])


def _frame() -> dict[str, np.ndarray]:
    """A 2 x 4 frame. Row 0 background, row 1 foreground; GT 0 marks missing LiDAR."""
    gt = np.array([[10.0, 20.0, 0.0, 40.0], [10.0, 25.0, 30.0, 0.0]])
    pred = np.array([[11.0, 20.0, 5.0, 0.0], [12.0, 25.0, 33.0, 8.0]])
    fg = np.array([[0, 0, 0, 0], [1, 1, 2, 2]], dtype=np.uint16)  # instance ids
    return {"pred_depth": pred, "gt_depth": gt, "foreground": fg}


def test_subsets_and_counts() -> None:
    m = depth_metrics(**_frame())
    # all: scored pixels (0,0) 0.1, (0,1) 0, (1,0) 0.2, (1,1) 0, (1,2) 0.1 -> mean 0.08
    assert m["absrel"]["all"] == pytest.approx(0.4 / 5)
    assert m["counts"]["depth"]["all"] == {"evaluated": 5, "no_gt": 2, "invalid_pred": 1, "frames": 1}
    # fg: (1,0) 0.2, (1,1) 0, (1,2) 0.1; (1,3) has no GT
    assert m["absrel"]["fg"] == pytest.approx(0.1)
    assert m["counts"]["depth"]["fg"] == {"evaluated": 3, "no_gt": 1, "invalid_pred": 0, "frames": 1}
    # fg_far (GT > 20 m): (1,1) and (1,2)
    assert m["absrel"]["fg_far"] == pytest.approx(0.05)
    assert m["rmse"]["fg_far"] == pytest.approx(math.sqrt(9 / 2))
    assert m["counts"]["depth"]["fg_far"]["evaluated"] == 2
    assert m["settings"]["far_depth_m"] == 20.0 and m["settings"]["reduction"] == "pixels"
    assert "epe" not in m and "disparity" not in m["counts"]


def test_far_threshold_is_a_parameter_and_empty_subsets_are_nan() -> None:
    m = depth_metrics(**_frame(), far_depth=35.0)
    for name in ("absrel", "silog", "silog_kitti_x100", "rmse"):
        assert math.isnan(m[name]["fg_far"])
    assert m["counts"]["depth"]["fg_far"] == {"evaluated": 0, "no_gt": 0, "invalid_pred": 0, "frames": 0}


def test_valid_region_excludes_padding_without_counting_it() -> None:
    frame = _frame()
    valid = np.ones((2, 4), dtype=bool)
    valid[:, 3] = False  # a padded column
    m = depth_metrics(**frame, valid=valid)
    assert m["counts"]["depth"]["all"] == {"evaluated": 5, "no_gt": 1, "invalid_pred": 0, "frames": 1}


def test_disparity_subsets_follow_gt_depth() -> None:
    frame = _frame()
    fb = 400.0  # f_u * baseline, px * m
    with np.errstate(divide="ignore"):
        gt_disp = np.where(frame["gt_depth"] > 0, fb / frame["gt_depth"], 0.0)
        pred_disp = np.where(frame["pred_depth"] > 0, fb / frame["pred_depth"], 0.0)
    m = depth_metrics(**frame, pred_disparity=pred_disp, gt_disparity=gt_disp)
    # fg_far pixels: (1,1) exact; (1,2) gt 400/30, pred 400/33 -> error 400 * 3 / 990
    assert m["epe"]["fg_far"] == pytest.approx(400 * 3 / 990 / 2)
    # all: errors 40 - 400/11 = 3.64 (> 3 and > 5 % of 40: outlier), 40 - 33.3 = 6.67 (outlier), others small
    assert m["d1"]["all"] == pytest.approx(2 / 5)
    assert m["counts"]["disparity"]["all"]["invalid_pred"] == 1


def test_accumulator_reductions() -> None:
    acc = DepthMetricAccumulator(with_disparity=False)
    fg = np.ones(2, dtype=bool)
    first = acc.add(np.array([2.0, 4.0]), np.array([1.0, 4.0]), fg)  # absrel 0.5 over 2 px
    acc.add(np.array([3.0]), np.array([3.0]), fg[:1])  # absrel 0 over 1 px
    acc.add(np.array([3.0]), np.array([0.0]), fg[:1])  # nothing scored in this frame
    assert first["absrel"]["all"] == pytest.approx(0.5)
    pixels = acc.result("pixels")
    frames = acc.result("frames")
    assert pixels["absrel"]["all"] == pytest.approx(1 / 3)
    assert frames["absrel"]["all"] == pytest.approx(0.25)  # mean over the 2 frames with pixels
    assert pixels["counts"]["depth"]["all"] == {"evaluated": 3, "no_gt": 1, "invalid_pred": 0, "frames": 2}
    assert pixels["settings"]["n_frames"] == 3
    # Pooled SILog uses pooled sums, not the mean of per-frame values: d = [ln 2, 0, 0].
    d = np.array([math.log(2), 0.0, 0.0])
    assert pixels["silog"]["all"] == pytest.approx(math.sqrt(np.mean(d**2) - np.mean(d) ** 2))
    assert frames["silog"]["all"] == pytest.approx((math.log(2) / 2 + 0.0) / 2)
    with pytest.raises(ValueError, match="reduction"):
        acc.result("images")  # type: ignore[arg-type]


def test_pooled_arrays_equal_accumulated_frames() -> None:
    rng = np.random.default_rng(0)
    gt = np.where(rng.random((3, 6, 8)) < 0.5, rng.uniform(1, 60, (3, 6, 8)), 0.0)
    pred = gt * rng.uniform(0.8, 1.2, gt.shape) + (gt == 0) * 5.0
    fg = rng.random(gt.shape) < 0.5
    acc = DepthMetricAccumulator(with_disparity=False)
    for i in range(3):
        acc.add(pred[i], gt[i], fg[i])
    pooled, streamed = depth_metrics(pred, gt, fg), acc.result("pixels")
    for name in ("absrel", "silog", "rmse"):
        for subset in ("all", "fg", "fg_far"):
            assert pooled[name][subset] == pytest.approx(streamed[name][subset])


def test_accumulator_checks_inputs() -> None:
    acc = DepthMetricAccumulator(with_disparity=True)
    with pytest.raises(ValueError, match="disparity"):
        acc.add(np.ones(3), np.ones(3), np.ones(3))
    with pytest.raises(ValueError, match="foreground"):
        acc.add(np.ones(3), np.ones(3), np.ones(4), pred_disparity=np.ones(3), gt_disparity=np.ones(3))
