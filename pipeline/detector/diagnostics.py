"""Where a detector loses its objects: recall of GT boxes by a set of candidate boxes (RPN proposals or
final detections) at 3D IoU thresholds.

Boxes are (N, 7) camera boxes of :mod:`pipeline.geometry.boxes` (rect frame, metres / radians); the 3D
IoU is :func:`pipeline.geometry.iou.box3d_overlap` (rotated BEV overlap times the height overlap).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.geometry.iou import box3d_overlap


class RecallCounter:
    """Accumulates, frame by frame, how many GT boxes some candidate reaches at each IoU threshold."""

    def __init__(self, thresholds: Sequence[float] = (0.5, 0.7)) -> None:
        self.thresholds = tuple(float(t) for t in thresholds)
        self.best: list[np.ndarray] = []

    def add(self, gt: np.ndarray, candidates: np.ndarray) -> None:
        """One frame: (G, 7) GT boxes, (P, 7) candidate boxes (either may be empty)."""
        g = np.asarray(gt, np.float64).reshape(-1, 7)
        c = np.asarray(candidates, np.float64).reshape(-1, 7)
        if len(g) == 0:
            return
        self.best.append(box3d_overlap(g, c).max(axis=1) if len(c) else np.zeros(len(g)))

    def values(self) -> list[float]:
        """The best IoU of every GT box added so far, in order (to merge counters of several shards)."""
        return [float(v) for v in np.concatenate(self.best)] if self.best else []

    def extend(self, values: Sequence[float]) -> None:
        """Add the best IoUs of another counter (its :meth:`values`), as if its frames were added here."""
        if len(values):
            self.best.append(np.asarray(values, np.float64))

    def result(self) -> dict[str, float | int | None]:
        """``gt`` (count), ``recall_<t>`` per threshold and ``mean_best_iou`` (None without GT)."""
        best = np.concatenate(self.best) if self.best else np.zeros(0)
        out: dict[str, float | int | None] = {"gt": int(len(best))}
        for t in self.thresholds:
            out[f"recall_{t:g}"] = float((best >= t).mean()) if len(best) else None
        out["mean_best_iou"] = float(best.mean()) if len(best) else None
        return out
