"""RoI point pooling, the canonical transform and the RCNN's RoI sampling (proposal targets).

RoIs and GT are (R, 7) camera boxes (:mod:`pipeline.geometry.boxes`: bottom centre, rect frame).
The *canonical* frame of a RoI has its origin at the RoI's bottom centre and its x axis along the
RoI's heading: a rect-frame point maps to ``(a, y - y_bottom, b)`` with ``a`` along l and ``b`` along
w, exactly :func:`pipeline.geometry.boxes.points_to_box_frame`; a box maps to the same centre
transform and ``ry - ry_roi``.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.detector.config import TargetConfig
from pipeline.detector.targets import enlarge_boxes
from pipeline.geometry.boxes import wrap_angle
from pipeline.geometry.iou import box3d_overlap


def to_canonical_points(points: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
    """(R, P, 3) rect-frame points, (R, 7) RoIs -> (R, P, 3) canonical coordinates ``(a, dy, b)``."""
    d = points - rois[:, None, 3:6]
    c, s = torch.cos(rois[:, 6])[:, None], torch.sin(rois[:, 6])[:, None]
    a = d[..., 0] * c - d[..., 2] * s
    b = d[..., 0] * s + d[..., 2] * c
    return torch.stack([a, d[..., 1], b], dim=-1)


def to_canonical_boxes(boxes: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
    """(R, 7) boxes in the rect frame -> (R, 7) boxes in the canonical frame of the matching RoI."""
    centre = to_canonical_points(boxes[:, None, 3:6], rois)[:, 0]
    return torch.cat([boxes[:, :3], centre, (boxes[:, 6] - rois[:, 6])[:, None]], dim=1)


def from_canonical_boxes(boxes: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`to_canonical_boxes` (heading wrapped to [-pi, pi))."""
    a, dy, b = boxes[:, 3], boxes[:, 4], boxes[:, 5]
    c, s = torch.cos(rois[:, 6]), torch.sin(rois[:, 6])
    x = a * c + b * s + rois[:, 3]
    z = -a * s + b * c + rois[:, 5]
    ry = torch.remainder(boxes[:, 6] + rois[:, 6] + torch.pi, 2 * torch.pi) - torch.pi
    return torch.stack([boxes[:, 0], boxes[:, 1], boxes[:, 2], x, dy + rois[:, 4], z, ry], dim=1)


def roi_pool(points: torch.Tensor, features: torch.Tensor, rois: torch.Tensor, num_samples: int,
             extra_width: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:  # fmt: skip
    """Pool the points of one frame inside each enlarged RoI.

    ``points`` (N, 3) rect frame, ``features`` (N, C), ``rois`` (R, 7). A RoI is grown by
    ``extra_width`` on every side (h, w, l += 2 extra, bottom y += extra); it takes the first
    ``num_samples`` points inside in index order, cycling (``k mod count``) when it holds fewer.
    Returns pooled xyz (R, S, 3), pooled features (R, S, C) and ``empty`` (R,) bool (no point: zeros).
    """
    r = rois.shape[0]
    if r == 0:
        return points.new_zeros(0, num_samples, 3), features.new_zeros(0, num_samples, features.shape[1]), \
            torch.zeros(0, dtype=torch.bool, device=points.device)  # fmt: skip
    big = rois.clone()
    big[:, 0:3] += 2 * extra_width
    big[:, 4] += extra_width
    local = to_canonical_points(points[None].expand(r, -1, -1), big)  # (R, N, 3)
    inside = (local[..., 0].abs() <= big[:, None, 2] / 2) & (local[..., 2].abs() <= big[:, None, 1] / 2) & \
        (local[..., 1] <= 0) & (local[..., 1] >= -big[:, None, 0])  # fmt: skip
    count = inside.sum(dim=1)
    rank = torch.cumsum(inside, dim=1) - 1
    k = torch.arange(num_samples, device=points.device)
    want = k[None, :] % count.clamp(min=1)[:, None]  # (R, S) rank wanted at slot k
    # index of the point with rank ``want`` among the inside points: searchsorted on the running count
    running = torch.cumsum(inside.to(torch.int64), dim=1)  # (R, N)
    idx = torch.searchsorted(running, (want + 1).contiguous())
    idx = idx.clamp(max=points.shape[0] - 1)
    del rank
    empty = count == 0
    pts = points[idx]
    fts = features[idx]
    pts = torch.where(empty[:, None, None], torch.zeros_like(pts), pts)
    fts = torch.where(empty[:, None, None], torch.zeros_like(fts), fts)
    return pts, fts, empty


def jitter_rois(rois: np.ndarray, gt: np.ndarray, rng: np.random.Generator, threshold: float,
                tries: int = 10) -> np.ndarray:  # fmt: skip
    """PointRCNN's ``aug_roi_by_noise`` ("multiple"): perturb each foreground RoI by one of five
    (position, size, angle) ranges until its 3D IoU with its GT is at least ``threshold`` (up to
    ``tries``, else the RoI is kept); with probability 0.2 the original RoI is kept."""
    ranges = ((0.2, 0.1, np.pi / 12), (0.3, 0.15, np.pi / 12), (0.5, 0.15, np.pi / 9),
              (0.8, 0.15, np.pi / 6), (1.0, 0.15, np.pi / 3))  # fmt: skip
    out = rois.copy()
    for i in range(len(rois)):
        if rng.random() < 0.2:
            continue
        pos, size, angle = ranges[int(rng.integers(len(ranges)))]
        for _ in range(tries):
            b = rois[i].copy()
            b[3:6] += (rng.random(3) - 0.5) / 0.5 * pos
            b[0:3] *= 1 + (rng.random(3) - 0.5) / 0.5 * size
            b[6] += (rng.random() - 0.5) / 0.5 * angle
            if box3d_overlap(b[None], gt[i][None])[0, 0] >= threshold:
                out[i] = b
                break
    return out


def sample_rois(rois: np.ndarray, roi_class: np.ndarray, gt: np.ndarray, gt_class: np.ndarray,
                cfg: TargetConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:  # fmt: skip
    """Sample ``cfg.rois_per_frame`` RoIs of one frame (GT boxes included as candidates) with targets.

    Foreground (3D IoU >= ``reg_fg_thresh``) up to ``fg_ratio`` of the budget, jittered; background
    split hard (``cls_bg_thresh_lo`` <= IoU < ``cls_bg_thresh``, ``hard_bg_ratio``) / easy. Returns
    ``rois`` (S, 7), ``roi_class`` (S,), ``gt`` (S, 7) matched GT, ``gt_class`` (S,), ``iou`` (S,),
    ``cls_label`` (S,) float32 (1 above ``cls_fg_thresh``, 0 below ``cls_bg_thresh``, -1 ignored)
    and ``reg_mask`` (S,) bool (IoU > ``reg_fg_thresh``).
    """
    n_want = cfg.rois_per_frame
    if len(gt):
        cand = np.concatenate([rois.reshape(-1, 7), gt], axis=0)
        cand_class = np.concatenate([roi_class.reshape(-1), gt_class])
        iou = box3d_overlap(cand, gt)
        best = iou.argmax(axis=1)
        best_iou = iou.max(axis=1)
    else:
        cand, cand_class = rois.reshape(-1, 7), roi_class.reshape(-1)
        best = np.zeros(len(cand), np.int64)
        best_iou = np.zeros(len(cand))
    fg = np.flatnonzero(best_iou >= cfg.reg_fg_thresh)
    hard = np.flatnonzero((best_iou < cfg.cls_bg_thresh) & (best_iou >= cfg.cls_bg_thresh_lo))
    easy = np.flatnonzero(best_iou < cfg.cls_bg_thresh_lo)
    n_fg = min(len(fg), int(round(n_want * cfg.fg_ratio))) if len(hard) + len(easy) else min(len(fg), n_want)
    if len(fg) and n_fg == 0:
        n_fg = min(len(fg), n_want)
    pick_fg = rng.choice(fg, n_fg, replace=len(fg) < n_fg) if n_fg else np.zeros(0, np.int64)
    n_bg = n_want - n_fg
    pick_bg = np.zeros(0, np.int64)
    if n_bg and len(hard) + len(easy):
        n_hard = int(round(n_bg * cfg.hard_bg_ratio)) if len(easy) else n_bg
        n_hard = n_hard if len(hard) else 0
        parts = []
        if n_hard:
            parts.append(rng.choice(hard, n_hard, replace=len(hard) < n_hard))
        if n_bg - n_hard:
            pool = easy if len(easy) else hard
            parts.append(rng.choice(pool, n_bg - n_hard, replace=len(pool) < n_bg - n_hard))
        pick_bg = np.concatenate(parts)
    elif n_bg and len(fg):  # only foreground candidates: fill with more of them
        pick_fg = np.concatenate([pick_fg, rng.choice(fg, n_bg, replace=True)])
    pick = np.concatenate([pick_fg, pick_bg]).astype(np.int64)
    out_rois = cand[pick].copy()
    if len(gt) == 0:
        zeros = np.zeros(len(pick))
        return {"rois": out_rois, "roi_class": cand_class[pick], "gt": np.zeros((len(pick), 7)),
                "gt_class": np.zeros(len(pick), np.int64), "iou": zeros, "cls_label": zeros.astype(np.float32),
                "reg_mask": zeros.astype(bool)}  # fmt: skip
    matched = gt[best[pick]]
    if cfg.roi_jitter and len(pick_fg):
        nf = len(pick_fg)
        out_rois[:nf] = jitter_rois(out_rois[:nf], matched[:nf], rng, cfg.reg_fg_thresh)
    iou_now = np.array([box3d_overlap(out_rois[i : i + 1], matched[i : i + 1])[0, 0] for i in range(len(pick))])
    label = np.full(len(pick), -1.0, np.float32)
    label[iou_now > cfg.cls_fg_thresh] = 1.0
    label[iou_now < cfg.cls_bg_thresh] = 0.0
    out_rois[:, 6] = wrap_angle(out_rois[:, 6])
    return {"rois": out_rois, "roi_class": cand_class[pick], "gt": matched, "gt_class": gt_class[best[pick]],
            "iou": iou_now, "cls_label": label, "reg_mask": iou_now > cfg.reg_fg_thresh}  # fmt: skip


__all__ = ["enlarge_boxes", "from_canonical_boxes", "jitter_rois", "roi_pool", "sample_rois",
           "to_canonical_boxes", "to_canonical_points"]  # fmt: skip
