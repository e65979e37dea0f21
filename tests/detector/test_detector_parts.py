"""Detector parts on hand-computable cases: box coder, focal loss, RPN labels, NMS, canonical frame, RoI pooling,
input sampling, augmentation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.detector.coder import BinLayout, decode, encode, one_hot_vector
from pipeline.detector.config import AugmentConfig, PointSampling
from pipeline.detector.data import GTDatabase, global_augment, gt_sample, sample_points
from pipeline.detector.losses import bin_regression_loss, sigmoid_focal_loss
from pipeline.detector.proposals import nms_aligned, nms_aligned_reference, nms_rotated
from pipeline.detector.roi import from_canonical_boxes, roi_pool, to_canonical_boxes, to_canonical_points
from pipeline.detector.targets import rpn_point_labels
from pipeline.geometry.boxes import corners_3d
from tests.detector import configs

POINTRCNN = PointSampling("pointrcnn", 40.0)

RPN_LAYOUT = BinLayout(3.0, 0.5, 12)
RCNN_LAYOUT = BinLayout(1.5, 0.5, 9, fine_heading=True)
CAR = torch.tensor([[1.5256, 1.6286, 3.8831]])


def test_layout_sizes_match_published() -> None:
    assert RPN_LAYOUT.size == 76
    assert RCNN_LAYOUT.size == 46


def test_encode_hand_values() -> None:
    # centre 1.2 m right of the point: shifted 4.2 -> bin 8 (4.0..4.5), residual (4.2 - 4.25) / 0.5 = -0.1
    box = torch.tensor([[1.5, 1.6, 3.9, 1.2, 2.0, -0.3, math.pi / 6]], dtype=torch.float64)
    t = encode(box, torch.zeros(1, 3, dtype=torch.float64), CAR.double(), RPN_LAYOUT)
    assert int(t["x_bin"]) == 8 and float(t["x_res"]) == pytest.approx(-0.1)
    assert int(t["z_bin"]) == 5 and float(t["z_res"]) == pytest.approx((2.7 - 2.75) / 0.5)
    assert float(t["y"]) == pytest.approx(2.0 - 0.75)  # gravity centre y - point y
    # ry = 30 deg: shifted by half a bin (15 deg) -> 45 deg -> bin 1 (30..60), residual 0 from its centre (45)
    assert int(t["ry_bin"]) == 1 and float(t["ry_res"]) == pytest.approx(0.0, abs=1e-9)
    assert t["size"][0, 0].item() == pytest.approx((1.5 - 1.5256) / 1.5256, rel=1e-5)


@pytest.mark.parametrize("layout", [RPN_LAYOUT, RCNN_LAYOUT])
def test_encode_decode_round_trip(layout: BinLayout) -> None:
    rng = np.random.default_rng(0)
    n = 200
    scope = layout.loc_scope * 0.95
    ref = torch.from_numpy(rng.uniform(-5, 5, (n, 3)))
    boxes = torch.from_numpy(np.column_stack([
        rng.uniform(1.3, 1.8, n), rng.uniform(1.4, 1.9, n), rng.uniform(3.2, 4.6, n),
        ref[:, 0].numpy() + rng.uniform(-scope, scope, n), rng.uniform(-1, 2, n),
        ref[:, 2].numpy() + rng.uniform(-scope, scope, n), rng.uniform(-np.pi, np.pi, n)]))  # fmt: skip
    if layout.fine_heading:  # RCNN headings are canonical: within 45 deg of the RoI's, either direction
        boxes[:, 6] = torch.from_numpy(rng.uniform(-0.78, 0.78, n) + np.pi * rng.integers(0, 2, n))
    means = CAR.double().expand(n, 3)
    t = encode(boxes, ref, means, layout)
    dec = decode(one_hot_vector(t, layout), ref, means, layout)
    assert torch.allclose(dec[:, :6], boxes[:, :6], atol=1e-6)
    d = torch.remainder(dec[:, 6] - boxes[:, 6] + math.pi, 2 * math.pi) - math.pi
    if layout.fine_heading:  # headings are folded: equal up to a half turn
        d = torch.remainder(d + math.pi / 2, math.pi) - math.pi / 2
    assert torch.allclose(d, torch.zeros_like(d), atol=1e-6)


def test_bin_loss_zero_for_perfect_residuals() -> None:
    box = torch.tensor([[1.5, 1.6, 3.9, 0.6, 1.0, 0.4, 0.2]])
    t = encode(box, torch.zeros(1, 3), CAR, RPN_LAYOUT)
    loss = bin_regression_loss(one_hot_vector(t, RPN_LAYOUT) * torch.tensor(1.0), t, RPN_LAYOUT)
    # the bins' cross-entropy with a logit margin of 10 over 11 others: 11 e^-10 each, three bins
    assert float(loss["total"]) == pytest.approx(3 * math.log(1 + 11 * math.exp(-10)) + 0.0, abs=1e-5)


def test_focal_loss_values() -> None:
    logits = torch.tensor([0.0, 0.0, 2.0])
    target = torch.tensor([1.0, 0.0, 1.0])
    out = sigmoid_focal_loss(logits, target, torch.ones(3))
    # p = 0.5: 0.25 * 0.25 * ln 2 for the positive, 0.75 * 0.25 * ln 2 for the negative
    assert out[0].item() == pytest.approx(0.25 * 0.25 * math.log(2))
    assert out[1].item() == pytest.approx(0.75 * 0.25 * math.log(2))
    p = 1 / (1 + math.exp(-2))
    assert out[2].item() == pytest.approx(0.25 * (1 - p) ** 2 * -math.log(p))
    assert sigmoid_focal_loss(logits, target, torch.tensor([1.0, 0.0, 1.0]))[1].item() == 0.0


def test_rpn_labels_ignore_band() -> None:
    box = np.array([[2.0, 2.0, 4.0, 0.0, 0.0, 10.0, 0.0]])  # x in [-2, 2], z in [9, 11], y in [-2, 0]
    pts = np.array([[0, -1, 10], [2.1, -1, 10], [2.3, -1, 10], [0, 0.1, 10], [0, -1, 20]], np.float32)
    cls, w, idx = rpn_point_labels(pts, box, np.array([0]), 1, extra=0.2)
    assert cls[:, 0].tolist() == [1, 0, 0, 0, 0]
    assert w.tolist() == [1, 0, 1, 0, 1]  # 2.1 m and 0.1 m below the bottom lie in the 0.2 m band
    assert idx.tolist() == [0, -1, -1, -1, -1]


def test_nms_cases() -> None:
    boxes = np.array([
        [1.5, 2.0, 4.0, 0.0, 0, 10.0, 0.0],   # A
        [1.5, 2.0, 4.0, 0.2, 0, 10.0, 0.0],   # B: IoU with A = 3.8 / 4.2 = 0.905
        [1.5, 2.0, 4.0, 2.0, 0, 10.0, 0.0],   # C: IoU with A = 2 / 6 = 0.333
        [1.5, 2.0, 4.0, 30.0, 0, 10.0, 0.0],  # D: disjoint
    ])  # fmt: skip
    scores = np.array([0.9, 0.8, 0.7, 0.1])
    assert nms_aligned(boxes, scores, 0.85).tolist() == [0, 2, 3]
    assert nms_aligned(boxes, scores, 0.3).tolist() == [0, 3]
    assert nms_aligned(boxes, scores, 0.85, max_keep=2).tolist() == [0, 2]
    rects = np.column_stack([boxes[:, 3] - 2, boxes[:, 5] - 1, boxes[:, 3] + 2, boxes[:, 5] + 1])
    assert nms_aligned_reference(rects, scores, 0.3).tolist() == [0, 3]
    # rotated: B turned by 90 deg overlaps A by 2 x 2 = 4 of 8 + 8 - 4 -> IoU 1/3
    rot = boxes.copy()
    rot[1, 3], rot[1, 6] = 0.0, np.pi / 2
    assert nms_rotated(rot[:2], scores[:2], 0.3).tolist() == [0]
    assert nms_rotated(rot[:2], scores[:2], 0.34).tolist() == [0, 1]
    # identical boxes suppress each other at any threshold below 1
    assert nms_rotated(np.repeat(boxes[:1], 3, 0), np.array([0.1, 0.5, 0.3]), 0.1).tolist() == [1]


def test_canonical_transform() -> None:
    roi = torch.tensor([[1.5, 1.6, 3.9, 5.0, 1.0, 20.0, np.pi / 2]])
    # heading ry = pi/2 points along -z: a point 2 m in front of the RoI (at z = 18) has a = 2
    p = torch.tensor([[[5.0, 0.5, 18.0], [6.0, 1.0, 20.0]]])
    c = to_canonical_points(p, roi)
    assert torch.allclose(c, torch.tensor([[[2.0, -0.5, 0.0], [0.0, 0.0, 1.0]]]), atol=1e-6)
    gt = torch.tensor([[1.4, 1.5, 4.0, 5.5, 1.1, 19.0, np.pi / 2 + 0.1]])
    can = to_canonical_boxes(gt, roi)
    assert torch.allclose(can[0, 3:], torch.tensor([1.0, 0.1, 0.5, 0.1]), atol=1e-5)
    assert torch.allclose(from_canonical_boxes(can, roi), gt, atol=1e-5)


def test_roi_pool_first_points_cycled_and_empty() -> None:
    roi = torch.tensor([[1.0, 1.0, 1.0, 0.0, 0.0, 10.0, 0.0], [1.0, 1.0, 1.0, 0.0, 0.0, 50.0, 0.0]])
    pts = torch.tensor([[0.0, -0.5, 10.0], [9.0, 0, 0], [0.4, -0.5, 10.2], [1.4, -0.5, 10.0], [1.6, 0, 10]])
    feats = torch.arange(5.0)[:, None]
    xyz, f, empty = roi_pool(pts, feats, roi, num_samples=5, extra_width=1.0)
    # enlarged box: x, z in +-1.5 around the centre, y in [-3, 1]: points 0, 2, 3 in index order, cycled
    assert f[0, :, 0].tolist() == [0, 2, 3, 0, 2]
    assert empty.tolist() == [False, True]
    assert torch.all(xyz[1] == 0)
    assert np.allclose(xyz[0, 1].numpy(), pts[2].numpy())
    # a pooled point is inside the enlarged box's corners' hull
    big = roi[0].numpy().astype(np.float64).copy()
    big[:3] += 2
    big[4] += 1
    c = corners_3d(big[None])[0]
    assert np.all(xyz[0].numpy() >= c.min(0) - 1e-6) and np.all(xyz[0].numpy() <= c.max(0) + 1e-6)


def test_sample_points_keeps_far_points() -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([np.zeros(100), np.zeros(100), np.r_[np.full(10, 50.0), np.full(90, 10.0)]])
    idx = sample_points(pts, 30, rng, POINTRCNN)
    assert len(idx) == 30 and len(set(idx.tolist())) == 30
    assert set(range(10)) <= set(idx.tolist())
    few = sample_points(pts[:20], 30, rng, POINTRCNN)
    assert set(few.tolist()) == set(range(20)) and len(few) == 30
    far = np.column_stack([np.zeros(50), np.zeros(50), np.full(50, 60.0)])
    assert len(set(sample_points(far, 30, rng, POINTRCNN).tolist())) == 30  # fallback: plain random choice
    a = sample_points(pts, 30, np.random.default_rng(5), POINTRCNN)
    assert np.array_equal(a, sample_points(pts, 30, np.random.default_rng(5), POINTRCNN))  # seeded: deterministic


def test_foreground_share_takes_that_share_from_the_foreground_and_the_rule_among_it() -> None:
    """Of 40 points from 20 foreground (5 of them at 50 m) and 80 ground ones, share 0.75 asks 30 of the
    foreground: it has 20, so all 20 and 20 ground points; share 0.25: 10 foreground points, the 5 far ones
    among them (PointRCNN's rule inside the foreground), and 30 ground points; share 0 ignores the kinds."""
    z = np.r_[np.full(5, 50.0), np.full(15, 10.0), np.full(80, 10.0)]
    pts = np.column_stack([np.zeros(100), np.zeros(100), z])
    kind = np.r_[np.zeros(20), np.ones(80)].astype(np.uint8)
    most = sample_points(pts, 40, np.random.default_rng(0), PointSampling("pointrcnn", 40.0, 0.75), kind)
    assert len(set(most.tolist())) == 40 and set(range(20)) <= set(most.tolist())
    quarter = sample_points(pts, 40, np.random.default_rng(0), PointSampling("pointrcnn", 40.0, 0.25), kind)
    assert len(set(quarter.tolist())) == 40 and (quarter < 20).sum() == 10 and set(range(5)) <= set(quarter.tolist())
    # too few ground points: the foreground fills the rest
    few_ground = np.r_[np.zeros(95), np.ones(5)].astype(np.uint8)
    idx = sample_points(pts, 40, np.random.default_rng(0), PointSampling("pointrcnn", 40.0, 0.25), few_ground)
    assert set(range(95, 100)) <= set(idx.tolist()) and len(set(idx.tolist())) == 40
    # off: the same draw as without kinds
    off = sample_points(pts, 40, np.random.default_rng(3), POINTRCNN, kind)
    assert np.array_equal(off, sample_points(pts, 40, np.random.default_rng(3), POINTRCNN))
    with pytest.raises(ValueError, match="kind"):
        sample_points(pts, 40, np.random.default_rng(0), PointSampling("pointrcnn", 40.0, 0.5))
    with pytest.raises(ValueError, match="foreground_share"):
        PointSampling("pointrcnn", 40.0, 1.5)


def test_gt_sampling_keeps_each_point_s_kind_and_pastes_foreground() -> None:
    """The frame's points inside a pasted box go with their kinds; the pasted object's points are kind 0."""
    rng = np.random.default_rng(0)
    ground = np.column_stack([rng.uniform(-10, 10, 200), np.full(200, 1.65), rng.uniform(5, 40, 200), np.ones(200)])
    sample = {"points": ground.astype(np.float32), "kind": np.ones(200, np.uint8), "boxes": np.zeros((0, 7)),
              "box_class": np.zeros(0, np.int64), "plane": np.array([0.0, -1.0, 0.0, 1.65])}  # fmt: skip
    obj = np.column_stack([rng.uniform(-0.3, 0.3, 30), rng.uniform(0.2, 1.5, 30), 20 + rng.uniform(-0.3, 0.3, 30),
                           np.ones(30)]).astype(np.float32)  # fmt: skip
    db = GTDatabase(np.array([[1.7, 0.6, 0.8, 0.0, 1.65, 20.0, 0.0]]), np.zeros(1, np.int64), [obj])
    aug = AugmentConfig(rotation=0.0, scale=(1.0, 1.0), flip=False, gt_sampling=True, gt_sample_min_points=5,
                        gt_sample_tries=10, hard_fraction=0.5, hard_max_points=100, gt_sample_range=(1, 2))  # fmt: skip
    out = gt_sample(sample, db, aug, rng)
    assert len(out["kind"]) == len(out["points"]) and (out["kind"] == 0).sum() == 30
    assert np.array_equal(out["points"][out["kind"] == 0], obj)


def _gt_sample_reference(sample: dict, db: GTDatabase, cfg: AugmentConfig, rng: np.random.Generator) -> dict:
    """PointRCNN's gt_aug written plainly: the IoU against every box, every point tested against every new box."""
    from pipeline.detector.data import AREA_SCOPE, _plane_height
    from pipeline.geometry.boxes import points_in_boxes
    from pipeline.geometry.iou import box3d_overlap

    n_extra = int(rng.integers(cfg.gt_sample_range[0], cfg.gt_sample_range[1]))
    hard = np.flatnonzero(np.array([len(p) <= cfg.hard_max_points for p in db.points]))
    easy = np.flatnonzero(np.array([len(p) > cfg.hard_max_points for p in db.points]))
    boxes, cls, pts, kind = list(sample["boxes"]), list(sample["box_class"]), sample["points"], sample["kind"]
    added: list[np.ndarray] = []
    for _ in range(cfg.gt_sample_tries):
        if len(added) >= n_extra:
            break
        pool = hard if (len(hard) and (rng.random() < cfg.hard_fraction or not len(easy))) else easy
        d = int(pool[rng.integers(len(pool))])
        box = db.boxes[d].copy()
        y = _plane_height(sample["plane"], box[3], box[5])
        move = box[4] - y
        box[4] = y
        if not (AREA_SCOPE[0][0] <= box[3] <= AREA_SCOPE[0][1] and AREA_SCOPE[2][0] <= box[5] <= AREA_SCOPE[2][1]):
            continue
        if boxes:
            grown = np.array(boxes, np.float64).reshape(-1, 7).copy()
            grown[:, 1:3] += 0.5
            cand = box.copy()
            cand[1:3] += 0.5
            if np.any(box3d_overlap(cand[None], grown) > 0):
                continue
        obj = db.points[d].copy()
        obj[:, 1] -= move
        tall = box.copy()
        tall[0] += 2.0
        keep = ~points_in_boxes(pts[:, :3], tall[None])[:, 0]
        pts, kind = pts[keep], kind[keep]
        added.append(obj)
        boxes.append(box)
        cls.append(int(db.box_class[d]))
    if not added:
        return sample
    return {"points": np.concatenate([pts, *added]).astype(np.float32),
            "kind": np.concatenate([kind, np.zeros(sum(len(a) for a in added), np.uint8)]),
            "boxes": np.array(boxes, np.float64).reshape(-1, 7), "box_class": np.array(cls, np.int64)}  # fmt: skip


def test_gt_sampling_matches_the_plain_algorithm_exactly() -> None:
    """The pre-filtered collision and removal tests give the very arrays of testing every box and point:
    crowded frames (collisions refused), objects pasted onto ground points (points removed), both pools."""
    rng = np.random.default_rng(4)
    objs, dboxes = [], []
    for _ in range(40):
        h, w, l = rng.uniform(1.4, 1.7), rng.uniform(1.5, 1.9), rng.uniform(3.5, 4.5)
        box = [h, w, l, rng.uniform(-25, 25), 1.65, rng.uniform(5, 60), rng.uniform(-np.pi, np.pi)]
        n = int(rng.choice([20, 300]))
        objs.append(np.column_stack([box[3] + rng.uniform(-1, 1, n), rng.uniform(0.2, 1.6, n),
                                     box[5] + rng.uniform(-1, 1, n), rng.random(n)]).astype(np.float32))  # fmt: skip
        dboxes.append(box)
    db = GTDatabase(np.array(dboxes), np.zeros(40, np.int64), objs)
    aug = AugmentConfig(rotation=0.0, scale=(1.0, 1.0), flip=False, gt_sampling=True, gt_sample_min_points=5,
                        gt_sample_tries=60, hard_fraction=0.6, hard_max_points=100, gt_sample_range=(8, 14))  # fmt: skip
    removed = pasted = 0
    for seed in range(8):
        g = np.random.default_rng(seed)
        n = 20000
        pts = np.column_stack([g.uniform(-30, 30, n), g.uniform(0.0, 1.7, n), g.uniform(2, 65, n),
                               g.random(n)]).astype(np.float32)  # fmt: skip
        own = db.boxes[g.choice(40, 5, replace=False)].copy()
        sample = {"points": pts, "kind": g.integers(1, 3, n).astype(np.uint8), "boxes": own,
                  "box_class": np.zeros(5, np.int64), "plane": np.array([0.01, -1.0, 0.02, 1.65])}  # fmt: skip
        ref = _gt_sample_reference(sample, db, aug, np.random.default_rng(seed))
        out = gt_sample(sample, db, aug, np.random.default_rng(seed))
        for key in ("points", "kind", "boxes", "box_class"):
            assert out[key].dtype == ref[key].dtype and np.array_equal(out[key], ref[key]), (seed, key)
        pasted += len(out["boxes"]) - 5
        removed += n - int((out["kind"] != 0).sum())  # the frame's points inside pasted boxes
    assert pasted >= 8 * 5 and removed > 100


def test_half_far_sampling_takes_half_of_the_points_beyond_the_split() -> None:
    """The paper's rule: of 40 points from 60 near (10 m) and 40 far (25 m) ones at a 20 m split, 20 each;
    a side with too few points gives all of them and the other side fills the rest."""
    half = PointSampling("half_far", 20.0)
    pts = np.column_stack([np.zeros(100), np.zeros(100), np.r_[np.full(60, 10.0), np.full(40, 25.0)]])
    idx = sample_points(pts, 40, np.random.default_rng(0), half)
    assert len(set(idx.tolist())) == 40 and (idx >= 60).sum() == 20
    few_far = np.column_stack([np.zeros(100), np.zeros(100), np.r_[np.full(95, 10.0), np.full(5, 25.0)]])
    idx = sample_points(few_far, 40, np.random.default_rng(0), half)
    assert set(range(95, 100)) <= set(idx.tolist()) and len(set(idx.tolist())) == 40
    few_near = np.column_stack([np.zeros(100), np.zeros(100), np.r_[np.full(7, 10.0), np.full(93, 25.0)]])
    idx = sample_points(few_near, 40, np.random.default_rng(0), half)
    assert set(range(7)) <= set(idx.tolist()) and (idx >= 7).sum() == 33
    # more far points than the budget: PointRCNN's rule falls back to a plain random choice, half_far keeps 20
    many_far = np.column_stack([np.zeros(100), np.zeros(100), np.r_[np.full(40, 10.0), np.full(60, 25.0)]])
    assert (sample_points(many_far, 40, np.random.default_rng(1), half) >= 40).sum() == 20
    with pytest.raises(ValueError, match="sampling must be one of"):
        PointSampling("half", 20.0)


def test_global_augment_keeps_points_in_boxes() -> None:
    from pipeline.geometry.boxes import points_in_boxes

    box = np.array([[1.5, 1.6, 3.9, 3.0, 1.6, 20.0, 0.4]])
    rng = np.random.default_rng(1)
    local = np.column_stack([rng.uniform(-1.8, 1.8, 50), rng.uniform(-1.4, -0.1, 50), rng.uniform(-0.7, 0.7, 50)])
    c, s = np.cos(0.4), np.sin(0.4)
    pts = np.column_stack([3 + local[:, 0] * c + local[:, 2] * s, 1.6 + local[:, 1],
                           20 - local[:, 0] * s + local[:, 2] * c, np.ones(50)]).astype(np.float32)  # fmt: skip
    assert points_in_boxes(pts[:, :3], box).all()
    for seed in range(6):
        out = global_augment({"points": pts, "boxes": box, "box_class": np.array([0])}, configs.augment(),
                             np.random.default_rng(seed))  # fmt: skip
        assert points_in_boxes(out["points"][:, :3], out["boxes"]).all()


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="classes"):
        configs.net(classes=("Truck",))
    with pytest.raises(ValueError, match="sa_npoints"):
        configs.net(num_points=1000)


def test_use_confidence_switches_the_input_channel() -> None:
    from pipeline.detector.data import prepare_input
    from pipeline.detector.network import RPN

    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-5, 5, 300), rng.uniform(0, 2, 300), rng.uniform(5, 30, 300),
                           rng.random(300)]).astype(np.float32)  # fmt: skip
    small = dict(num_points=128, width=0.125, sa_npoints=(64, 32, 16, 8))
    for use in (True, False):
        raw, inp = prepare_input(pts, 128, use, np.random.default_rng(1), POINTRCNN)
        assert raw.shape == (128, 4) and inp.shape == (128, 4 if use else 3)
        if use:
            assert np.allclose(inp[:, 3], raw[:, 3] - 0.5)
        rpn = RPN(configs.net(use_confidence=use, **small)).eval()  # type: ignore[arg-type]
        with torch.no_grad():
            out = rpn(torch.from_numpy(inp[None]))
        assert out["cls"].shape == (1, 128, 1) and out["reg"].shape == (1, 128, 76)
        with pytest.raises(RuntimeError):  # the other channel count does not fit the first layer
            other = np.column_stack([raw[:, :3], raw[:, 3]]) if not use else raw[:, :3]
            rpn(torch.from_numpy(np.ascontiguousarray(other, np.float32)[None]))


def test_rpn_and_rcnn_losses_and_detection_on_a_tiny_net() -> None:
    from pipeline.detector.data import prepare_input
    from pipeline.detector.model import PointRCNN, RCNNPhase, collate, detect_batch, rcnn_loss, rpn_loss

    torch.manual_seed(0)
    cfg = configs.net(num_points=256, width=0.125, sa_npoints=(128, 64, 32, 8), roi_points=32,
                            rcnn_npoints=(8, 4), rcnn_nsample=8)  # fmt: skip
    model = PointRCNN(cfg)
    rng = np.random.default_rng(0)
    box = np.array([[1.5, 1.6, 3.9, 1.0, 1.6, 12.0, 0.2]])
    pts = np.column_stack([rng.uniform(-4, 4, 600), rng.uniform(0, 1.6, 600), rng.uniform(8, 16, 600),
                           rng.random(600)]).astype(np.float32)  # fmt: skip
    samples = []
    for boxes in (box, np.zeros((0, 7))):
        raw, inp = prepare_input(pts, 256, True, rng, POINTRCNN)
        samples.append({"input": inp, "raw": raw, "boxes": boxes, "box_class": np.zeros(len(boxes), np.int64)})
    batch = collate(samples)
    losses = rpn_loss(model.rpn, batch, cfg, configs.targets())
    assert torch.isfinite(losses["total"]) and float(losses["rpn_loc"].detach()) > 0
    losses["total"].backward()
    phase = RCNNPhase(model.rpn, model.rcnn, configs.train_proposals(pre_nms=200, post_nms=16), configs.targets(rois_per_frame=8))
    phase.train()
    assert not phase.rpn.training  # the RPN stays fixed in eval mode
    out = rcnn_loss(phase, batch)
    assert isinstance(out["total"], torch.Tensor) and torch.isfinite(out["total"])
    # no proposal and no GT box in the batch: a zero loss, no crash
    empty = RCNNPhase(model.rpn, model.rcnn, configs.train_proposals(split_depth=0.0, max_depth=0.0), configs.targets())
    none = rcnn_loss(empty.train(), collate([samples[1]]))
    assert float(torch.as_tensor(none["total"]).detach()) == 0.0
    model.eval()
    res = detect_batch(model.rpn, model.rcnn, batch["points"], batch["raw"], configs.detect(score_threshold=0.0))
    assert len(res) == 2 and all(r["boxes"].shape[1] == 7 and len(r["score"]) == len(r["boxes"]) for r in res)
    assert all(np.all(np.diff(r["score"]) <= 0) for r in res)  # best first


def test_two_class_group_losses_and_detection() -> None:
    from pipeline.detector.data import prepare_input
    from pipeline.detector.model import PointRCNN, RCNNPhase, collate, detect_batch, rcnn_loss, rpn_loss

    torch.manual_seed(1)
    cfg = configs.net(classes=("Pedestrian", "Cyclist"), num_points=256, width=0.125,
                            sa_npoints=(128, 64, 32, 8), roi_points=32, rcnn_npoints=(8, 4), rcnn_nsample=8)  # fmt: skip
    model = PointRCNN(cfg)
    rng = np.random.default_rng(2)
    boxes = np.array([[1.7, 0.6, 0.8, 0.0, 1.6, 10.0, 0.0], [1.7, 0.6, 1.8, 3.0, 1.6, 12.0, 1.0]])
    pts = np.column_stack([rng.uniform(-4, 6, 800), rng.uniform(-0.1, 1.6, 800), rng.uniform(8, 14, 800),
                           rng.random(800)]).astype(np.float32)  # fmt: skip
    raw, inp = prepare_input(pts, 256, True, rng, POINTRCNN)
    batch = collate([{"input": inp, "raw": raw, "boxes": boxes, "box_class": np.array([0, 1])}])
    losses = rpn_loss(model.rpn, batch, cfg, configs.targets())
    assert model.rpn(batch["points"])["cls"].shape == (1, 256, 2) and torch.isfinite(losses["total"])
    phase = RCNNPhase(model.rpn, model.rcnn, configs.train_proposals(pre_nms=200, post_nms=16), configs.targets(rois_per_frame=8))
    out = rcnn_loss(phase.train(), batch)
    assert torch.isfinite(torch.as_tensor(out["total"]).detach())
    res = detect_batch(model.eval().rpn, model.rcnn, batch["points"], batch["raw"], configs.detect(score_threshold=0.0))
    assert set(res[0]["cls"].tolist()) <= {0, 1}


def test_an_empty_scope_is_its_own_error_type_and_crosses_a_process_boundary() -> None:
    """Detection counts a frame without points in the area scope by the error's type, not its text."""
    import pickle

    from pipeline.detector.data import DetectorInputError, EmptyScopeError, prepare_input
    from pipeline.detector.model import PointRCNN
    from pipeline.detector.run import detect_points

    outside = np.array([[0.0, 0.0, -5.0, 0.5], [50.0, 1.0, 10.0, 0.5]], np.float32)  # behind / beside the scope
    with pytest.raises(EmptyScopeError, match="no point inside"):
        prepare_input(outside, 64, True, np.random.default_rng(0), POINTRCNN)
    err = pickle.loads(pickle.dumps(EmptyScopeError("frame 000001: no point inside")))
    assert type(err) is EmptyScopeError and str(err) == "frame 000001: no point inside"
    assert isinstance(err, DetectorInputError) and isinstance(err, ValueError)
    model = PointRCNN(configs.net(num_points=64, width=0.125, sa_npoints=(32, 16, 8, 4), roi_points=16,
                                  rcnn_npoints=(8, 4), rcnn_nsample=8)).eval()  # fmt: skip
    assert detect_points(model, outside, configs.detect(), POINTRCNN, np.random.default_rng(0)) is None
    with pytest.raises(IndexError):  # any other error (here: a cloud without its 4th channel) still propagates
        detect_points(model, np.zeros((5, 3), np.float32) + [0.0, 1.0, 10.0], configs.detect(), POINTRCNN,
                      np.random.default_rng(0))
