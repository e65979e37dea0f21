"""RPN proposals (decode, distance-split top-N, axis-aligned BEV NMS) and the final rotated BEV NMS.

Boxes: (P, 7) camera boxes (:mod:`pipeline.geometry.boxes`), scores (P,) higher is better.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

from pipeline.detector.config import ProposalConfig
from pipeline.geometry.iou import bev_overlap


def aligned_bev_rects(boxes: np.ndarray) -> np.ndarray:
    """(P, 7) camera boxes -> (P, 4) ``[x - l/2, z - w/2, x + l/2, z + w/2]`` (heading ignored, as
    PointRCNN's ``normal`` NMS)."""
    b = np.asarray(boxes, np.float64).reshape(-1, 7)
    return np.column_stack([b[:, 3] - b[:, 2] / 2, b[:, 5] - b[:, 1] / 2, b[:, 3] + b[:, 2] / 2, b[:, 5] + b[:, 1] / 2])


def nms_aligned_reference(rects: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """Greedy NMS of (P, 4) axis-aligned rectangles: indices kept, best first (IoU > threshold suppressed)."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    for i in order:
        ok = True
        for j in keep:
            w = min(rects[i, 2], rects[j, 2]) - max(rects[i, 0], rects[j, 0])
            h = min(rects[i, 3], rects[j, 3]) - max(rects[i, 1], rects[j, 1])
            inter = max(w, 0.0) * max(h, 0.0)
            union = (rects[i, 2] - rects[i, 0]) * (rects[i, 3] - rects[i, 1]) + \
                (rects[j, 2] - rects[j, 0]) * (rects[j, 3] - rects[j, 1]) - inter  # fmt: skip
            if union > 0 and inter / union > threshold:
                ok = False
                break
        if ok:
            keep.append(int(i))
    return np.array(keep, np.int64)


@njit(cache=True, nogil=True)
def _nms_aligned(
    rects: np.ndarray, order: np.ndarray, threshold: float, max_keep: int
) -> np.ndarray:  # pragma: no cover
    n = len(order)
    suppressed = np.zeros(n, np.bool_)
    keep = np.empty(n, np.int64)
    k = 0
    for a in range(n):
        if suppressed[a]:
            continue
        i = order[a]
        keep[k] = i
        k += 1
        if k >= max_keep:
            break
        ai = (rects[i, 2] - rects[i, 0]) * (rects[i, 3] - rects[i, 1])
        for b in range(a + 1, n):
            if suppressed[b]:
                continue
            j = order[b]
            w = min(rects[i, 2], rects[j, 2]) - max(rects[i, 0], rects[j, 0])
            h = min(rects[i, 3], rects[j, 3]) - max(rects[i, 1], rects[j, 1])
            if w <= 0 or h <= 0:
                continue
            inter = w * h
            union = ai + (rects[j, 2] - rects[j, 0]) * (rects[j, 3] - rects[j, 1]) - inter
            if union > 0 and inter / union > threshold:
                suppressed[b] = True
    return keep[:k]


def nms_aligned(boxes: np.ndarray, scores: np.ndarray, threshold: float, max_keep: int | None = None) -> np.ndarray:
    """Axis-aligned BEV NMS of (P, 7) camera boxes (numba): kept indices, best first."""
    order = np.argsort(-np.asarray(scores), kind="stable").astype(np.int64)
    rects = aligned_bev_rects(boxes)
    return _nms_aligned(rects, order, float(threshold), int(max_keep if max_keep is not None else len(order) or 1))


def nms_rotated(boxes: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """Greedy NMS with the rotated BEV IoU of :mod:`pipeline.geometry.iou`: kept indices, best first."""
    b = np.asarray(boxes, np.float64).reshape(-1, 7)
    if len(b) == 0:
        return np.zeros(0, np.int64)
    order = np.argsort(-np.asarray(scores), kind="stable")
    iou = bev_overlap(b[order], b[order])
    suppressed = np.zeros(len(b), bool)
    keep = []
    for a in range(len(b)):
        if suppressed[a]:
            continue
        keep.append(order[a])
        suppressed |= iou[a] > threshold
    return np.array(keep, np.int64)


def select_proposals(boxes: torch.Tensor, scores: torch.Tensor, cfg: ProposalConfig) -> np.ndarray:
    """PointRCNN's distance-based selection of one frame: indices into (P, 7) ``boxes``.

    Boxes with centre depth in (0, split] and (split, max] take ``near_fraction`` and the rest of the
    pre-NMS and post-NMS budgets; each range is NMSed on its own. A range without boxes contributes
    nothing (the published code asserts there; pseudo-LiDAR clouds can trigger it).
    """
    b = boxes.detach().cpu().numpy().astype(np.float64)
    s = scores.detach().cpu().numpy().astype(np.float64)
    z = b[:, 5]
    keep = []
    ranges = ((0.0, cfg.split_depth, cfg.near_fraction), (cfg.split_depth, cfg.max_depth, 1 - cfg.near_fraction))
    for lo, hi, frac in ranges:
        idx = np.flatnonzero((z > lo) & (z <= hi))
        if len(idx) == 0:
            continue
        pre = max(1, int(cfg.pre_nms * frac))
        post = max(1, int(cfg.post_nms * frac))
        idx = idx[np.argsort(-s[idx], kind="stable")[:pre]]
        kept = nms_aligned(b[idx], s[idx], cfg.nms_threshold, max_keep=post)
        keep.append(idx[kept])
    if not keep:
        return np.zeros(0, np.int64)
    out = np.concatenate(keep)
    return out[np.argsort(-s[out], kind="stable")]
