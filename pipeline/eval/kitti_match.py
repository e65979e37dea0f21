"""The KITTI object devkit's matching, score thresholds and precision (``evaluate_object.cpp``), in numba.

Shape glossary: F frames; G ground-truth objects and D detections of all frames, stored frame after
frame (``gt_off`` (F + 1,), ``det_off`` (F + 1,) int64); P = sum over frames of D_f * G_f
detection/GT pairs, those of frame f at ``pair_off[f]`` and row-major over (detection, GT): pair
``pair_off[f] + j * G_f + i`` is (detection j, GT i) of frame f. Overlaps are therefore never
computed across frames.

Flags per class and difficulty, as the devkit's ``cleanData`` sets them:

* ``ignored_gt`` (G,) int8: 0 counts (the recall denominator), 1 ignored (a neighbour class, or the
  class itself but too hard: it may absorb a detection, which then is neither TP nor FP), -1 other
  class (DontCare included: never matched);
* ``ignored_det`` (D,) int8: 1 below the difficulty's height limit (any class: it may be assigned to
  a GT, which then is neither TP nor FN, and is never an FP), 0 the class, -1 other class;
* ``is_dc`` (G,) bool: a DontCare region, which absorbs unmatched detections whose overlap with it
  (``dc_overlap``, criterion: fraction of the detection) exceeds the class's minimum overlap.

Matching follows ``computeStatistics``: ground truths in file order, each taking among the
remaining candidates with overlap strictly above the minimum the highest-scoring one (first pass,
which collects the true-positive scores) or the best-overlapping one, a counted detection winning
over one below the height limit (second pass, at each score threshold). Ties go to the detection
that comes first in its file.
"""

from __future__ import annotations

import numpy as np
from numba import njit

N_SAMPLE_PTS = 41  # recall positions 0, 1/40, ..., 1
_NO_DETECTION = -10000000.0  # the devkit's NO_DETECTION sentinel score


@njit(cache=True)
def tp_scores(
    gt_off: np.ndarray, det_off: np.ndarray, pair_off: np.ndarray, ignored_gt: np.ndarray,
    ignored_det: np.ndarray, score: np.ndarray, overlap: np.ndarray, min_overlap: float,
) -> np.ndarray:  # fmt: skip
    """First pass (``compute_fp = false``): the scores (K,) float64 of all true positives."""
    out = np.empty(len(ignored_gt))
    n_out = 0
    max_det = 0
    for f in range(len(gt_off) - 1):
        max_det = max(max_det, det_off[f + 1] - det_off[f])
    assigned = np.zeros(max_det, np.bool_)
    for f in range(len(gt_off) - 1):
        g0, ng = gt_off[f], gt_off[f + 1] - gt_off[f]
        d0, nd = det_off[f], det_off[f + 1] - det_off[f]
        p0 = pair_off[f]
        assigned[:nd] = False
        for i in range(ng):
            if ignored_gt[g0 + i] == -1:
                continue
            det_idx = -1
            valid = _NO_DETECTION
            for j in range(nd):
                if ignored_det[d0 + j] == -1 or assigned[j]:
                    continue
                if overlap[p0 + j * ng + i] > min_overlap and score[d0 + j] > valid:
                    det_idx = j
                    valid = score[d0 + j]
            if det_idx < 0:
                continue
            assigned[det_idx] = True
            if ignored_gt[g0 + i] == 0 and ignored_det[d0 + det_idx] == 0:
                out[n_out] = score[d0 + det_idx]
                n_out += 1
    return out[:n_out]


@njit(cache=True)
def get_thresholds(scores: np.ndarray, n_gt: int) -> np.ndarray:
    """The devkit's ``getThresholds``: from the TP scores, the (T <= 41,) descending scores whose
    recall (TPs at or above / n_gt) lies nearest each of the 41 recall positions."""
    v = np.sort(scores)[::-1]
    out = np.empty(N_SAMPLE_PTS + 1)
    n_out = 0
    current_recall = 0.0
    for i in range(len(v)):
        l_recall = (i + 1) / n_gt
        r_recall = (i + 2) / n_gt if i < len(v) - 1 else l_recall
        if (r_recall - current_recall) < (current_recall - l_recall) and i < len(v) - 1:
            continue
        if n_out < N_SAMPLE_PTS:
            out[n_out] = v[i]
            n_out += 1
        current_recall += 1.0 / (N_SAMPLE_PTS - 1.0)
    return out[:n_out]


@njit(cache=True)
def pr_counts(
    gt_off: np.ndarray, det_off: np.ndarray, pair_off: np.ndarray, ignored_gt: np.ndarray,
    ignored_det: np.ndarray, is_dc: np.ndarray, score: np.ndarray, overlap: np.ndarray,
    dc_overlap: np.ndarray, min_overlap: float, thresholds: np.ndarray, gt_alpha: np.ndarray,
    det_alpha: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Second pass (``compute_fp = true``) at each of the (T,) thresholds: (T,) int64 TP, FP, FN and
    (T,) float64 summed orientation similarity ``(1 + cos(alpha_gt - alpha_det)) / 2`` of the TPs."""
    n_t = len(thresholds)
    tp = np.zeros(n_t, np.int64)
    fp = np.zeros(n_t, np.int64)
    fn = np.zeros(n_t, np.int64)
    sim = np.zeros(n_t)
    max_det, max_gt = 0, 0
    for f in range(len(gt_off) - 1):
        max_det = max(max_det, det_off[f + 1] - det_off[f])
        max_gt = max(max_gt, gt_off[f + 1] - gt_off[f])
    assigned = np.zeros(max_det, np.bool_)
    rel_det = np.empty(max_det, np.int64)  # detections of the class or below the height limit
    rel_gt = np.empty(max_gt, np.int64)  # GT of the class or a neighbour
    dcs = np.empty(max_gt, np.int64)
    for f in range(len(gt_off) - 1):
        g0, ng = gt_off[f], gt_off[f + 1] - gt_off[f]
        d0 = det_off[f]
        p0 = pair_off[f]
        n_rg, n_rd, n_dc = 0, 0, 0
        for i in range(ng):
            if ignored_gt[g0 + i] != -1:
                rel_gt[n_rg] = i
                n_rg += 1
            if is_dc[g0 + i]:
                dcs[n_dc] = i
                n_dc += 1
        for j in range(det_off[f + 1] - d0):
            if ignored_det[d0 + j] != -1:
                rel_det[n_rd] = j
                n_rd += 1
        if n_rg == 0 and n_rd == 0:
            continue
        for t in range(n_t):
            thr = thresholds[t]
            for jj in range(n_rd):
                assigned[rel_det[jj]] = False
            for ii in range(n_rg):
                i = rel_gt[ii]
                det_idx = -1
                max_ov = 0.0
                assigned_ignored = False
                for jj in range(n_rd):
                    j = rel_det[jj]
                    if assigned[j] or score[d0 + j] < thr:
                        continue
                    ov = overlap[p0 + j * ng + i]
                    if ov <= min_overlap:
                        continue
                    if ignored_det[d0 + j] == 0 and (ov > max_ov or assigned_ignored):
                        max_ov = ov
                        det_idx = j
                        assigned_ignored = False
                    elif ignored_det[d0 + j] == 1 and det_idx < 0:
                        det_idx = j
                        assigned_ignored = True
                if det_idx < 0:
                    if ignored_gt[g0 + i] == 0:
                        fn[t] += 1
                    continue
                assigned[det_idx] = True
                if ignored_gt[g0 + i] == 0 and ignored_det[d0 + det_idx] == 0:
                    tp[t] += 1
                    sim[t] += (1.0 + np.cos(gt_alpha[g0 + i] - det_alpha[d0 + det_idx])) / 2.0
            n_fp = 0
            for jj in range(n_rd):
                j = rel_det[jj]
                if not assigned[j] and ignored_det[d0 + j] == 0 and score[d0 + j] >= thr:
                    n_fp += 1
            # Unassigned counted detections inside a DontCare region are not false positives.
            for kk in range(n_dc):
                k = dcs[kk]
                for jj in range(n_rd):
                    j = rel_det[jj]
                    if assigned[j] or ignored_det[d0 + j] != 0 or score[d0 + j] < thr:
                        continue
                    if dc_overlap[p0 + j * ng + k] > min_overlap:
                        assigned[j] = True
                        n_fp -= 1
            fp[t] += n_fp
    return tp, fp, fn, sim


def precision_curves(tp: np.ndarray, fp: np.ndarray, similarity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) counts -> (41,) interpolated precision and orientation similarity (each the max over
    this and all higher recall positions; positions past the last threshold are 0)."""
    prec = np.zeros(N_SAMPLE_PTS)
    aos = np.zeros(N_SAMPLE_PTS)
    n_t = len(tp)
    denom = (tp + fp).astype(np.float64)
    ok = denom > 0  # the devkit divides by zero here; a threshold with no TP or FP has precision 0
    prec[:n_t][ok] = tp[ok] / denom[ok]
    aos[:n_t][ok] = similarity[ok] / denom[ok]
    prec = np.maximum.accumulate(prec[::-1])[::-1]
    aos = np.maximum.accumulate(aos[::-1])[::-1]
    return prec, aos


def ap_r11(curve: np.ndarray) -> float:
    """AP in percent over the 11 recall positions 0, 0.1, ..., 1 (points 0, 4, ..., 40 of 41)."""
    return float(np.sum(curve[0:N_SAMPLE_PTS:4]) / 11 * 100)


def ap_r40(curve: np.ndarray) -> float:
    """AP in percent over the 40 recall positions 1/40, ..., 1 (points 1..40 of 41)."""
    return float(np.sum(curve[1:N_SAMPLE_PTS]) / 40 * 100)
