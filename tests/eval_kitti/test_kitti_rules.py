"""Each rule of the KITTI devkit on small hand-computable sets.

Most cases repeat one frame 50 times (:func:`replicate`): with >= 41 counted GT whose detections share
one score, the devkit picks 41 equal score thresholds, so every AP is exactly 100 x the precision at
that score; a rule that turns a detection into a false positive halves it to 50.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from kitti_eval_builders import as_det, dontcare, obj, replicate, table

from pipeline.eval import kitti_match as km
from pipeline.eval.kitti import DIFFICULTIES, evaluate
from pipeline.geometry import iou
from pipeline.kitti.labels import Labels

BOX = ("bbox", "bev", "3d")


def ap(result: dict, cls: str = "Car", setting: str = "strict", metric: str = "bbox", rec: str = "R40",
       diff: str = "moderate") -> float:  # fmt: skip
    return result["ap"][cls][setting][metric][rec][diff]


def all_ap(result: dict, cls: str, metrics: tuple[str, ...] = BOX, settings=("strict", "loose")) -> set:
    return {
        result["ap"][cls][s][m][r][d]
        for s in settings for m in metrics for r in ("R11", "R40") for d in DIFFICULTIES
    }  # fmt: skip


CAR = obj("Car")
ELSEWHERE = {"bbox": (300, 100, 400, 200), "box3d": (1.5, 1.6, 4.0, 5.0, 1.6, 20.0, 0.0)}


def row_frame(rng: np.random.Generator) -> tuple[list[dict], list[dict]]:
    """A frame of objects side by side (no two overlap), every class and rule represented."""
    kinds = ["Car", "Pedestrian", "Cyclist"] + list(
        rng.choice(["Car", "Van", "Pedestrian", "Person_sitting", "Cyclist", "Truck", "Car"], 4)
    )
    gt, det = [], []
    for k, kind in enumerate(kinds):
        h_px = 60.0 if k < 3 else float(rng.choice([20.0, 30.0, 45.0, 80.0]))
        occ, trunc = (0, 0.0) if k < 3 else (int(rng.integers(0, 4)), float(rng.choice([0.0, 0.2, 0.4, 0.8])))
        ry = float(rng.uniform(-3, 3))
        o = obj(
            kind, (20 + 150 * k, 150, 120 + 150 * k, 150 + h_px), (1.6, 1.0, 2.0, -14 + 4.0 * k, 1.6, 30.0, ry),
            trunc=trunc, occ=occ, alpha=float(rng.uniform(-3, 3)),
        )  # fmt: skip
        gt.append(o)
        if kind in ("Car", "Pedestrian", "Cyclist"):
            det.append(as_det(o, float(rng.uniform(0.1, 1.0))))
    gt.append(dontcare((1100, 150, 1200, 200)))
    return gt, det


def test_identical_detections_give_100_in_every_metric():
    rng = np.random.default_rng(0)
    frames = [row_frame(rng) for _ in range(60)]
    result = evaluate([table(g) for g, _ in frames], [table(d, det=True) for _, d in frames])
    for cls in ("Car", "Pedestrian", "Cyclist"):
        assert min(result["n_valid_gt"][cls].values()) >= 41
        assert all_ap(result, cls, ("bbox", "bev", "3d", "aos")) == {100.0}


def test_van_is_ignored_for_car_and_person_sitting_for_pedestrian():
    van = obj("Van", **ELSEWHERE)
    result = evaluate(*replicate([CAR, van], [as_det(CAR, 0.9), as_det(van, 0.9, "Car")]))
    assert all_ap(result, "Car") == {100.0}
    assert result["n_valid_gt"]["Car"]["easy"] == 50
    truck = obj("Truck", **ELSEWHERE)  # not a neighbour class: the detection on it is a false positive
    result = evaluate(*replicate([CAR, truck], [as_det(CAR, 0.9), as_det(truck, 0.9, "Car")]))
    assert all_ap(result, "Car") == {50.0}

    ped = obj("Pedestrian", bbox=(100, 100, 140, 200), box3d=(1.7, 0.6, 0.8, 0.0, 1.6, 20.0, 0.0))
    sitting = obj("Person_sitting", bbox=(300, 100, 340, 200), box3d=(1.2, 0.6, 0.8, 5.0, 1.6, 20.0, 0.0))
    result = evaluate(*replicate([ped, sitting], [as_det(ped, 0.9), as_det(sitting, 0.9, "Pedestrian")]))
    assert all_ap(result, "Pedestrian") == {100.0}
    cyc = dict(sitting, type="Cyclist")
    result = evaluate(*replicate([ped, cyc], [as_det(ped, 0.9), as_det(cyc, 0.9, "Pedestrian")]))
    assert all_ap(result, "Pedestrian") == {50.0}


def test_dontcare_absorbs_an_unmatched_detection_in_2d():
    stray = as_det(obj(**ELSEWHERE), 0.9, bbox=(310, 110, 390, 190))
    result = evaluate(*replicate([CAR, dontcare((300, 100, 400, 200))], [as_det(CAR, 0.9), stray]))
    assert all_ap(result, "Car", ("bbox", "aos")) == {100.0}
    # The devkit tests DontCare with the metric's own overlap; DontCare has no 3D box (location -1000).
    assert all_ap(result, "Car", ("bev", "3d")) == {50.0}
    result = evaluate(*replicate([CAR], [as_det(CAR, 0.9), stray]))
    assert all_ap(result, "Car", ("bbox",)) == {50.0}


def test_dontcare_overlap_is_the_fraction_of_the_detection_inside():
    stray = as_det(obj(**ELSEWHERE), 0.9)  # bbox (300, 100, 400, 200)
    big = dontcare((250, 50, 550, 250))  # contains the detection: IoU 1/6, fraction 1
    partial = dontcare((320, 100, 400, 200))  # fraction 0.8 > 0.7 (IoU 0.8 too)
    too_little = dontcare((340, 100, 400, 200))  # fraction 0.6 <= 0.7
    for region, expected in ((big, 100.0), (partial, 100.0), (too_little, 50.0)):
        result = evaluate(*replicate([CAR, region], [as_det(CAR, 0.9), stray]))
        assert all_ap(result, "Car", ("bbox",)) == {expected}


def test_detection_below_the_height_limit_is_ignored():
    small = as_det(obj(**ELSEWHERE), 0.9, bbox=(300, 100, 400, 130))  # 30 px: < 40 (easy), >= 25
    result = evaluate(*replicate([CAR], [as_det(CAR, 0.9), small]))
    for metric in BOX:
        for rec in ("R11", "R40"):
            assert ap(result, metric=metric, rec=rec, diff="easy") == 100.0
            assert ap(result, metric=metric, rec=rec, diff="moderate") == 50.0
            assert ap(result, metric=metric, rec=rec, diff="hard") == 50.0


def test_overlap_equal_to_the_threshold_is_not_a_match():
    gt = obj("Car", bbox=(100, 100, 170, 200))  # 70 x 100 inside the detection's 100 x 100: IoU 0.7
    assert iou.box2d_overlap(np.array([[100.0, 100, 200, 200]]), np.array([gt["bbox"]]))[0, 0] == 0.7
    result = evaluate(*replicate([gt], [as_det(gt, 0.9, bbox=(100, 100, 200, 200))]))
    assert all_ap(result, "Car", ("bbox",)) == {0.0}
    assert all_ap(result, "Car", ("bev", "3d")) == {100.0}
    result = evaluate(*replicate([gt], [as_det(gt, 0.9, bbox=(100, 100, 199, 200))]))  # IoU 0.707
    assert all_ap(result, "Car", ("bbox",)) == {100.0}

    ped = obj("Pedestrian", bbox=(100, 100, 140, 200), box3d=(1.75, 0.5, 1.5, 0.0, 1.5, 10.0, 0.0))
    shifted = as_det(ped, 0.9, box3d=(1.75, 0.5, 1.5, 0.5, 1.5, 10.0, 0.0))  # a third of l: BEV IoU 1/2
    b = np.array([ped["box3d"], shifted["box3d"]])
    assert iou.bev_overlap(b[1:], b[:1])[0, 0] == 0.5
    result = evaluate(*replicate([ped], [shifted]))
    assert all_ap(result, "Pedestrian", ("bev",), ("strict",)) == {0.0}  # needs > 0.5
    assert all_ap(result, "Pedestrian", ("bev",), ("loose",)) == {100.0}  # needs > 0.25


def test_strict_inequality_in_the_matching_kernels():
    off = np.array([0, 1], np.int64)
    flags = np.zeros(1, np.int8)
    score = np.array([0.9])
    for overlap, n_tp in ((0.7, 0), (np.nextafter(0.7, 1.0), 1)):
        ov = np.array([overlap])
        assert len(km.tp_scores(off, off, off, flags, flags, score, ov, 0.7)) == n_tp
        tp, fp, fn, _ = km.pr_counts(off, off, off, flags, flags, np.zeros(1, np.bool_), score, ov, ov, 0.7,
                                     score, np.zeros(1), np.zeros(1))  # fmt: skip
        assert (tp[0], fp[0], fn[0]) == (n_tp, 1 - n_tp, 1 - n_tp)


def test_duplicate_detections_make_one_tp_and_one_fp():
    result = evaluate(*replicate([CAR], [as_det(CAR, 0.9), as_det(CAR, 0.9)]))
    assert all_ap(result, "Car", ("bbox", "bev", "3d", "aos")) == {50.0}
    # A lower-scored duplicate lies below every threshold (all TPs score 0.9): never counted.
    result = evaluate(*replicate([CAR], [as_det(CAR, 0.9), as_det(CAR, 0.8)]))
    assert all_ap(result, "Car") == {100.0}


def test_empty_frames():
    gt, det = replicate([CAR], [as_det(CAR, 0.9)])
    base = evaluate(gt, det)
    with_empty = evaluate(gt + [Labels()] * 20, det + [Labels()] * 20)
    assert with_empty["ap"] == base["ap"]
    assert with_empty["n_valid_gt"] == base["n_valid_gt"]
    only_det = [table([as_det(CAR, 0.9)], det=True)] * 50  # frames without GT: detections are FPs
    assert all_ap(evaluate(gt + [Labels()] * 50, det + only_det), "Car") == {50.0}
    nothing = evaluate([Labels()] * 3, [Labels()] * 3)
    assert all_ap(nothing, "Car", ("bbox", "bev", "3d", "aos")) == {0.0}
    assert nothing["n_valid_gt"]["Car"] == {"easy": 0, "moderate": 0, "hard": 0}


def test_difficulty_assignment():
    # (2D height px, occlusion, truncation) -> counted in (easy, moderate, hard)
    cases = [
        ((40.5, 0, 0.0), (1, 1, 1)),
        ((40.0, 0, 0.0), (0, 1, 1)),  # exactly the height limit is ignored (devkit: height <= 40)
        ((39.5, 0, 0.0), (0, 1, 1)),
        ((25.5, 1, 0.3), (0, 1, 1)),  # truncation exactly 0.3 counts
        ((25.0, 0, 0.0), (0, 0, 0)),
        ((24.5, 0, 0.0), (0, 0, 0)),
        ((50.0, 2, 0.0), (0, 0, 1)),
        ((50.0, 0, 0.15), (1, 1, 1)),
        ((50.0, 0, 0.16), (0, 1, 1)),
        ((50.0, 0, 0.5), (0, 0, 1)),
        ((50.0, 0, 0.51), (0, 0, 0)),
        ((50.0, 3, 0.0), (0, 0, 0)),  # occlusion "unknown"
    ]
    for (height, occ, trunc), counted in cases:
        gt = table([obj("Car", bbox=(100, 100, 200, 100 + height), trunc=trunc, occ=occ)])
        n = evaluate([gt], [Labels()])["n_valid_gt"]["Car"]
        assert (n["easy"], n["moderate"], n["hard"]) == counted, (height, occ, trunc)


@pytest.mark.parametrize("limit_index", [0, 1])
@pytest.mark.parametrize("offset", [-0.5, 0.0, 0.5])
def test_ground_truth_height_at_under_and_over_each_limit(limit_index: int, offset: float):
    """GT of height h counts when h > limit (easy 40, moderate/hard 25): at the limit it is ignored."""
    limit = (40.0, 25.0)[limit_index]
    height = limit + offset
    gt = table([obj("Car", bbox=(100, 100, 200, 100 + height))])
    n = evaluate([gt], [Labels()])["n_valid_gt"]["Car"]
    counted = height > limit
    if limit_index == 0:
        assert n["easy"] == int(counted) and n["moderate"] == 1
    else:
        assert n["easy"] == 0 and n["moderate"] == n["hard"] == int(counted)


@pytest.mark.parametrize("height, ignored_in_moderate", [(24.0, True), (24.9, True), (25.0, False), (25.1, False)])
def test_detection_height_is_truncated_then_compared_with_less_than(height: float, ignored_in_moderate: bool):
    """A stray detection of height h is ignored when int(h) < 25; else it is a false positive (AP 50)."""
    stray = as_det(obj(**ELSEWHERE), 0.9, bbox=(300, 100, 400, 100 + height))
    result = evaluate(*replicate([CAR], [as_det(CAR, 0.9), stray]))
    assert ap(result, diff="moderate") == (100.0 if ignored_in_moderate else 50.0)
    assert ap(result, diff="easy") == 100.0  # below 40 px in every case


def test_scaled_height_limits_select_the_objects_of_a_scaled_image():
    """Half-resolution images: limits 20 / 12.5 / 12.5 px count the objects the devkit counts at full size."""
    heights = [20.0, 20.5, 12.5, 13.0]
    gt = table([obj("Car", bbox=(100 * k, 100, 100 * k + 50, 100 + h)) for k, h in enumerate(heights)])
    full = table([obj("Car", bbox=(200 * k, 200, 200 * k + 100, 200 + 2 * h)) for k, h in enumerate(heights)])
    scaled = evaluate([gt], [Labels()], min_height=(20.0, 12.5, 12.5))
    assert scaled["n_valid_gt"]["Car"] == evaluate([full], [Labels()])["n_valid_gt"]["Car"]
    assert scaled["n_valid_gt"]["Car"] == {"easy": 1, "moderate": 3, "hard": 3}
    assert scaled["min_height"] == [20.0, 12.5, 12.5]
    # a stray detection 12.9 px high: int(12.9) = 12 < 12.5, ignored (at full size 25.8 -> 25, kept)
    stray = as_det(obj(**ELSEWHERE), 0.9, bbox=(300, 100, 400, 112.9))
    one = evaluate(*replicate([CAR], [as_det(CAR, 0.9), stray]), min_height=(20.0, 12.5, 12.5))
    assert ap(one, diff="moderate") == 100.0
    with pytest.raises(ValueError, match="min_height"):
        evaluate([gt], [Labels()], min_height=(40.0, 25.0))


def test_too_hard_ground_truth_absorbs_its_detection():
    occluded = obj("Car", occ=1, **ELSEWHERE)
    result = evaluate(*replicate([CAR, occluded], [as_det(CAR, 0.9), as_det(occluded, 0.9)]))
    assert result["n_valid_gt"]["Car"] == {"easy": 50, "moderate": 100, "hard": 100}
    assert all_ap(result, "Car") == {100.0}  # in easy the second detection is neither TP nor FP


def test_interpolated_precision_on_a_hand_computed_curve():
    # 40 GT, one per frame, found with scores 1.00, 0.99, ..., 0.61: with 40 GT every TP score is a
    # threshold, threshold k giving recall (k + 1) / 40. Ten FPs score 0.805, between the 20th and the
    # 21st TP: precision is 1 up to k = 19, then (k + 1) / (k + 11), rising to 40 / 50 at k = 39, so
    # the interpolated curve is 1 for k <= 19, 0.8 for 20 <= k <= 39, 0 at k = 40.
    gt = [table([CAR])] * 40
    det = []
    for i in range(40):
        objs = [as_det(CAR, 1.0 - i / 100)]
        if i < 10:
            objs.append(as_det(obj(**ELSEWHERE), 0.805))
        det.append(table(objs, det=True))
    result = evaluate(gt, det, curves=True)
    curve = np.array(result["curves"]["Car"]["strict"]["bbox"]["moderate"])
    np.testing.assert_allclose(curve, [1.0] * 20 + [0.8] * 20 + [0.0])
    assert ap(result, rec="R11") == pytest.approx((5 * 1.0 + 5 * 0.8) / 11 * 100)  # 81.82
    assert ap(result, rec="R40") == pytest.approx((19 * 1.0 + 20 * 0.8) / 40 * 100)  # 87.5


def test_thresholds_sit_at_recall_positions_by_index():
    # The devkit stores the precision of the k-th threshold at recall position k / 40: one GT found
    # perfectly fills position 0 only (R11 = 1/11, R40 = 0); 40 GT fill positions 0..39.
    one = evaluate([table([CAR])], [table([as_det(CAR, 0.9)], det=True)])
    assert ap(one, rec="R11") == pytest.approx(100 / 11)
    assert ap(one, rec="R40") == 0.0
    assert len(km.get_thresholds(np.linspace(1, 0.5, 40), 40)) == 40
    assert len(km.get_thresholds(np.full(50, 0.9), 50)) == 41
    assert len(km.get_thresholds(np.full(25, 0.9), 50)) == 21


def test_orientation_similarity():
    quarter = as_det(CAR, 0.9, alpha=CAR["alpha"] + math.pi / 2)
    result = evaluate(*replicate([CAR], [quarter]))
    values = all_ap(result, "Car", ("aos",))
    assert min(values) == pytest.approx(50.0, abs=1e-5) and max(values) == pytest.approx(50.0, abs=1e-5)
    assert all_ap(result, "Car", ("bbox",)) == {100.0}
    opposite = as_det(CAR, 0.9, alpha=CAR["alpha"] + math.pi)
    assert max(all_ap(evaluate(*replicate([CAR], [opposite])), "Car", ("aos",))) == pytest.approx(
        0.0, abs=1e-9
    )
    unknown = as_det(CAR, 0.9, alpha=-10.0)  # the devkit's "no orientation": AOS is not computed
    assert all_ap(evaluate(*replicate([CAR], [unknown])), "Car", ("aos",)) == {None}


def test_bad_input_raises():
    with pytest.raises(ValueError, match="frame b"):
        evaluate([table([CAR])] * 2, [Labels(), table([CAR])], frame_ids=["a", "b"])  # no score column
    with pytest.raises(ValueError):
        evaluate([table([CAR])], [])
    with pytest.raises(ValueError, match="Van"):
        evaluate([table([CAR])], [Labels()], classes=["Van"])


def test_equal_overlaps_go_to_the_detection_listed_first():
    # Two detections with the same box and score: the first in the file is the TP (its alpha is right,
    # the second's is opposite), so AOS = similarity 1 over 2 detections = 50.
    dets = [as_det(CAR, 0.9), as_det(CAR, 0.9, alpha=CAR["alpha"] + math.pi)]
    result = evaluate(*replicate([CAR], dets))
    assert all_ap(result, "Car", ("bbox",)) == {50.0}
    assert all_ap(result, "Car", ("aos",)) == {50.0}


def test_small_detection_of_any_class_takes_part_in_matching():
    # Devkit quirk, kept: a detection below the height limit is ignored whatever its class, and ignored
    # detections are candidates. A 24 px Pedestrian box scoring higher than the exact Car detection takes
    # a 26 px Car in the first pass at moderate (limit 25), so no TP score exists and AP is 0 there;
    # at easy the Car is too small to count at all.
    gt = obj("Car", bbox=(100, 100, 200, 126))
    small = as_det(gt, 0.95, "Pedestrian", bbox=(100, 101, 200, 125))
    result = evaluate(*replicate([gt], [as_det(gt, 0.5), small]))
    assert result["n_valid_gt"]["Car"]["moderate"] == 50
    assert all_ap(result, "Car", ("bbox",)) == {0.0}
    result = evaluate(*replicate([gt], [as_det(gt, 0.5), dict(small, score=0.4)]))
    assert ap(result, diff="moderate") == 100.0
    # In the second pass such a detection makes its GT neither TP nor FN.
    off = np.array([0, 1], np.int64)
    tp, fp, fn, _ = km.pr_counts(off, off, off, np.zeros(1, np.int8), np.ones(1, np.int8), np.zeros(1, np.bool_),
                                 np.array([0.9]), np.array([0.95]), np.zeros(1), 0.7, np.array([0.9]),
                                 np.zeros(1), np.zeros(1))  # fmt: skip
    assert (tp[0], fp[0], fn[0]) == (0, 0, 0)
