"""A slow, literal transcription of the devkit's evaluation loops, object by object, for parity tests.

It follows the structure of ``evaluate_object.cpp`` (cleanData, computeStatistics with and without
false positives, getThresholds, eval_class) with plain Python lists, and computes overlaps with the
plain reference geometry, so it shares no code with the numba kernels it checks.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.geometry.iou import convex_intersection_area_reference
from pipeline.kitti.labels import Labels

MIN_HEIGHT = (40, 25, 25)
MAX_OCCLUSION = (0, 1, 2)
MAX_TRUNCATION = (0.15, 0.3, 0.5)
N_SAMPLE_PTS = 41
NO_DETECTION = -10000000.0


def _objects(t: Labels) -> list[dict]:
    out = []
    for k in range(len(t)):
        x1, y1, x2, y2 = (float(v) for v in t.bbox[k])
        h, w, l = (float(v) for v in t.dimensions[k])
        x, y, z = (float(v) for v in t.location[k])
        out.append({
            "type": str(t.type[k]), "x1": x1, "y1": y1, "x2": x2, "y2": y2, "alpha": float(t.alpha[k]),
            "trunc": t.truncated[k], "occ": int(t.occluded[k]), "h": h, "w": w, "l": l, "t1": x, "t2": y, "t3": z,
            "ry": float(t.rotation_y[k]), "score": None if t.score is None else float(t.score[k]),
        })  # fmt: skip
    return out


def image_overlap(d: dict, g: dict, criterion: int = -1) -> float:
    w = min(d["x2"], g["x2"]) - max(d["x1"], g["x1"])
    h = min(d["y2"], g["y2"]) - max(d["y1"], g["y1"])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    a = (d["x2"] - d["x1"]) * (d["y2"] - d["y1"])
    b = (g["x2"] - g["x1"]) * (g["y2"] - g["y1"])
    return inter / (a + b - inter) if criterion == -1 else inter / a


def _polygon(o: dict) -> np.ndarray:
    c, s = math.cos(o["ry"]), math.sin(o["ry"])
    pts = []
    for a, b in (
        (o["l"] / 2, o["w"] / 2),
        (o["l"] / 2, -o["w"] / 2),
        (-o["l"] / 2, -o["w"] / 2),
        (-o["l"] / 2, o["w"] / 2),
    ):
        pts.append((c * a + s * b + o["t1"], -s * a + c * b + o["t3"]))
    return np.array(pts)


def _bev_inter(d: dict, g: dict) -> float:
    if min(d["l"], d["w"], g["l"], g["w"]) <= 0:
        return 0.0
    return convex_intersection_area_reference(_polygon(d), _polygon(g))


def ground_overlap(d: dict, g: dict, criterion: int = -1) -> float:
    inter = _bev_inter(d, g)
    a, b = d["l"] * d["w"], g["l"] * g["w"]
    return inter / (a + b - inter) if criterion == -1 else inter / a


def box3d_overlap(d: dict, g: dict, criterion: int = -1) -> float:
    inter = _bev_inter(d, g)
    ymax = min(d["t2"], g["t2"])
    ymin = max(d["t2"] - d["h"], g["t2"] - g["h"])
    vol = inter * max(0.0, ymax - ymin)
    a, b = d["h"] * d["l"] * d["w"], g["h"] * g["l"] * g["w"]
    return vol / (a + b - vol) if criterion == -1 else vol / a


OVERLAP = {"bbox": image_overlap, "bev": ground_overlap, "3d": box3d_overlap}
NEIGHBOUR = {"car": "van", "pedestrian": "person_sitting"}


def clean_data(cls: str, gt: list[dict], det: list[dict], diff: int):
    i_gt, dc, i_det, n_gt = [], [], [], 0
    for g in gt:
        height = g["y2"] - g["y1"]
        if g["type"].lower() == cls.lower():
            valid = 1
        elif NEIGHBOUR.get(cls.lower()) == g["type"].lower():
            valid = 0
        else:
            valid = -1
        max_trunc = np.asarray(MAX_TRUNCATION[diff], dtype=np.asarray(g["trunc"]).dtype)
        ignore = g["occ"] > MAX_OCCLUSION[diff] or g["trunc"] > max_trunc or height <= MIN_HEIGHT[diff]
        if valid == 1 and not ignore:
            i_gt.append(0)
            n_gt += 1
        elif valid == 0 or (ignore and valid == 1):
            i_gt.append(1)
        else:
            i_gt.append(-1)
    for g in gt:
        if g["type"] == "DontCare":
            dc.append(g)
    for d in det:
        valid = 1 if d["type"].lower() == cls.lower() else -1
        height = int(abs(d["y1"] - d["y2"]))
        if height < MIN_HEIGHT[diff]:
            i_det.append(1)
        elif valid == 1:
            i_det.append(0)
        else:
            i_det.append(-1)
    return i_gt, dc, i_det, n_gt


def compute_statistics(gt, det, dc, i_gt, i_det, compute_fp, overlap, min_ov, thresh=0.0):
    tp = fp = fn = 0
    sim = 0.0
    v = []
    delta = []
    assigned = [False] * len(det)
    ignored_thr = [compute_fp and d["score"] < thresh for d in det]
    for i, g in enumerate(gt):
        if i_gt[i] == -1:
            continue
        det_idx, valid, max_ov, assigned_ign = -1, NO_DETECTION, 0.0, False
        for j, d in enumerate(det):
            if i_det[j] == -1 or assigned[j] or ignored_thr[j]:
                continue
            ov = overlap(d, g, -1)
            if not compute_fp and ov > min_ov and d["score"] > valid:
                det_idx, valid = j, d["score"]
            elif compute_fp and ov > min_ov and (ov > max_ov or assigned_ign) and i_det[j] == 0:
                max_ov, det_idx, valid, assigned_ign = ov, j, 1, False
            elif compute_fp and ov > min_ov and valid == NO_DETECTION and i_det[j] == 1:
                det_idx, valid, assigned_ign = j, 1, True
        if valid == NO_DETECTION and i_gt[i] == 0:
            fn += 1
        elif valid != NO_DETECTION and (i_gt[i] == 1 or i_det[det_idx] == 1):
            assigned[det_idx] = True
        elif valid != NO_DETECTION:
            tp += 1
            v.append(det[det_idx]["score"])
            delta.append(g["alpha"] - det[det_idx]["alpha"])
            assigned[det_idx] = True
    if compute_fp:
        for j in range(len(det)):
            if not (assigned[j] or i_det[j] == -1 or i_det[j] == 1 or ignored_thr[j]):
                fp += 1
        nstuff = 0
        for c in dc:
            for j, d in enumerate(det):
                if assigned[j] or i_det[j] in (-1, 1) or ignored_thr[j]:
                    continue
                if overlap(d, c, 0) > min_ov:
                    assigned[j] = True
                    nstuff += 1
        fp -= nstuff
        sim = sum((1.0 + math.cos(x)) / 2.0 for x in delta)
    return tp, fp, fn, sim, v


def get_thresholds(v: list[float], n_gt: int) -> list[float]:
    v = sorted(v, reverse=True)
    t, current = [], 0.0
    for i in range(len(v)):
        l_recall = (i + 1) / n_gt
        r_recall = (i + 2) / n_gt if i < len(v) - 1 else l_recall
        if (r_recall - current) < (current - l_recall) and i < len(v) - 1:
            continue
        t.append(v[i])
        current += 1.0 / (N_SAMPLE_PTS - 1.0)
    return t


def eval_class(gts, dets, cls, diff, metric, min_ov):
    """(41,) precision and AOS curves of one class, difficulty and metric."""
    memo: dict[tuple[int, int, int], float] = {}

    def overlap(d: dict, g: dict, criterion: int) -> float:  # the devkit's boxoverlap, remembered
        key = (id(d), id(g), criterion)
        if key not in memo:
            memo[key] = OVERLAP[metric](d, g, criterion)
        return memo[key]

    frames, v, n_gt = [], [], 0
    for gt, det in zip(gts, dets):
        i_gt, dc, i_det, n = clean_data(cls, gt, det, diff)
        n_gt += n
        frames.append((gt, det, dc, i_gt, i_det))
        v += compute_statistics(gt, det, dc, i_gt, i_det, False, overlap, min_ov)[4]
    thresholds = get_thresholds(v, n_gt) if n_gt else []
    prec, aos = [0.0] * N_SAMPLE_PTS, [0.0] * N_SAMPLE_PTS
    for k, thr in enumerate(thresholds):
        tp = fp = 0
        sim = 0.0
        for gt, det, dc, i_gt, i_det in frames:
            a, b, _, s, _ = compute_statistics(gt, det, dc, i_gt, i_det, True, overlap, min_ov, thr)
            tp, fp, sim = tp + a, fp + b, sim + s
        prec[k] = tp / (tp + fp) if tp + fp else 0.0
        aos[k] = sim / (tp + fp) if tp + fp else 0.0
    for k in range(len(thresholds)):
        prec[k] = max(prec[k:])
        aos[k] = max(aos[k:])
    return prec, aos


def evaluate_literal(gt_tables: list[Labels], det_tables: list[Labels], cls: str, diff: int, metric: str,
                     min_ov: float) -> tuple[list[float], list[float]]:  # fmt: skip
    return eval_class(
        [_objects(t) for t in gt_tables], [_objects(t) for t in det_tables], cls, diff, metric, min_ov
    )
