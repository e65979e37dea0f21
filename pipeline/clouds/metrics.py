"""Measurements of the clouds against the labels (val split):

* ``fg_in_box``: the fraction of foreground points inside a GT 3D box of the group's classes enlarged by
  ``margin`` (0.5 m) on every side -- how much of the "foreground" is on an object;
* ``moderate_boxes_with_10_points``: the fraction of the group's moderate GT boxes (KITTI rule: box height
  >= 25 px times ``height_scale``, occlusion <= 1, truncation <= 0.3, easy boxes included) holding at
  least ``min_points`` (10) cloud points (foreground or ground) -- what a detector can find at all;
* the fitted plane's angle (degrees) and camera-height error (m) against the frame's GT plane where the
  data has one (the synthetic world writes it; ``plane`` is NaN or absent otherwise);
* the number of frames whose fit fell back to the nominal plane.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.eval.kitti import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT
from pipeline.geometry.boxes import points_in_boxes
from pipeline.geometry.planes import plane_angle_deg, plane_height_error
from pipeline.kitti.labels import Labels

BOX_MARGIN = 0.5  # metres
MIN_POINTS = 10


def enlarge_boxes(boxes: np.ndarray, margin: float) -> np.ndarray:
    """(N, 7) camera boxes (h, w, l, x, y, z, ry; bottom centre, rect frame) grown by ``margin`` m on every side."""
    out = np.asarray(boxes, dtype=np.float64).copy()
    out[:, :3] += 2 * margin
    out[:, 4] += margin  # y points down: the bottom moves down
    return out


def moderate(labels: Labels, height_scale: float = 1.0) -> np.ndarray:
    """(N,) bool: labels that count at KITTI's moderate level (easy included), heights times ``height_scale``."""
    height = labels.bbox[:, 3] - labels.bbox[:, 1]
    return ((height >= MIN_HEIGHT[1] * height_scale) & (labels.occluded <= MAX_OCCLUSION[1])
            & (labels.occluded >= 0) & (labels.truncated <= MAX_TRUNCATION[1]))  # fmt: skip


def frame_measurements(values: np.ndarray, kind: np.ndarray, plane: np.ndarray, fallback: bool, labels: Labels,
                       classes: list[str], gt_plane: np.ndarray | None, height_scale: float = 1.0,
                       margin: float = BOX_MARGIN, min_points: int = MIN_POINTS,
                       fg_classes: list[str] | None = None) -> dict[str, Any]:  # fmt: skip
    """One frame's counts for :func:`summarize` (``values`` (M, 4+) rect m, ``kind`` (M,) 0 fg / 1 ground).

    Moderate boxes are those of ``classes``; a foreground point is in a box of ``fg_classes`` (default
    ``classes``; the clouds' foreground classes, Van beside Car)."""
    ours = np.isin(labels.type, classes)
    boxes = labels.boxes()[ours]
    fg_boxes = labels.boxes()[np.isin(labels.type, fg_classes if fg_classes is not None else classes)]
    fg = values[kind == 0, :3]
    if len(fg) and len(fg_boxes):
        fg_in = int(points_in_boxes(fg, enlarge_boxes(fg_boxes, margin)).any(axis=1).sum())
    else:
        fg_in = 0
    mod = moderate(labels.select(np.flatnonzero(ours)), height_scale) if len(boxes) else np.zeros(0, bool)
    if mod.any() and len(values):
        per_box = points_in_boxes(values[:, :3], boxes[mod]).sum(axis=0)
    else:
        per_box = np.zeros(int(mod.sum()), np.int64)
    out: dict[str, Any] = {"fg_points": len(fg), "fg_in_box": fg_in, "moderate_boxes": int(mod.sum()),
                           "moderate_boxes_ok": int((per_box >= min_points).sum()), "fallback": bool(fallback)}  # fmt: skip
    if gt_plane is not None and np.all(np.isfinite(gt_plane)):
        out["angle_deg"] = plane_angle_deg(plane, gt_plane)
        out["height_m"] = plane_height_error(plane, gt_plane)
    return out


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals and fractions over the frames' :func:`frame_measurements`."""
    fg = sum(r["fg_points"] for r in records)
    boxes = sum(r["moderate_boxes"] for r in records)
    fitted = [r for r in records if "angle_deg" in r and not r["fallback"]]
    with_gt = [r for r in records if "angle_deg" in r]

    def stats(key: str, rows: list[dict[str, Any]]) -> dict[str, float]:
        v = np.array([r[key] for r in rows], np.float64)
        if not len(v):
            return {"mean": float("nan"), "median": float("nan"), "p90": float("nan")}
        return {"mean": float(v.mean()), "median": float(np.median(v)), "p90": float(np.quantile(v, 0.9))}

    return {
        "frames": len(records),
        "fg_points": int(fg),
        "fg_in_box_fraction": sum(r["fg_in_box"] for r in records) / fg if fg else float("nan"),
        "box_margin_m": BOX_MARGIN,
        "moderate_boxes": int(boxes),
        "moderate_boxes_with_10_points": sum(r["moderate_boxes_ok"] for r in records) / boxes if boxes else float("nan"),
        "plane_fallback_frames": int(sum(r["fallback"] for r in records)),
        "plane_angle_error_deg": stats("angle_deg", with_gt),
        "plane_height_error_m": stats("height_m", with_gt),
        "plane_angle_error_deg_fitted": stats("angle_deg", fitted),
        "plane_height_error_m_fitted": stats("height_m", fitted),
        "frames_with_gt_plane": len(with_gt),
    }
