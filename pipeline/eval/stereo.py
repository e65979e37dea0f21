"""Stereo evaluation: disparity and depth errors on all / foreground / far-foreground pixels, and the
confidence analysis of the paper's Fig. 5 (disparity error per 5 % confidence bin, Spearman's rho).

Ground truth is the projected sparse LiDAR depth (the real measurement) unless the caller passes the
completed depth. Foreground pixels for the confidence analysis are those of the evaluated class group.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import spearmanr

from pipeline.eval.depth import FAR_DEPTH, DepthMetricAccumulator
from pipeline.geometry.frames import depth_to_disparity, disparity_to_depth

CONFIDENCE_BIN = 0.05


class StereoEvaluator:
    """Accumulates one class group's stereo errors frame by frame."""

    def __init__(self, far_depth: float = FAR_DEPTH, bin_width: float = CONFIDENCE_BIN) -> None:
        self.depth = DepthMetricAccumulator(far_depth=far_depth, with_disparity=True)
        self.bin_width = bin_width
        self.conf: list[np.ndarray] = []
        self.err: list[np.ndarray] = []
        self.seconds: list[float] = []

    def add(self, disparity: np.ndarray, confidence: np.ndarray, gt_depth: np.ndarray, fg: np.ndarray,
            focal_u: float, baseline: float, seconds: float | None = None) -> None:  # fmt: skip
        """One frame: ``disparity`` (H, W) px predicted, ``confidence`` (H, W), ``gt_depth`` (H, W) m (0 =
        none), ``fg`` (H, W) bool; f_u (px) and baseline (m) of the frame."""
        pred_depth = disparity_to_depth(disparity, focal_u, baseline)
        gt_disp = depth_to_disparity(gt_depth.astype(np.float64), focal_u, baseline).astype(np.float32)
        self.depth.add(pred_depth, gt_depth, fg, pred_disparity=disparity, gt_disparity=gt_disp)
        scored = fg & (gt_depth > 0) & (disparity > 0)
        self.conf.append(confidence[scored].astype(np.float32))
        self.err.append(np.abs(disparity[scored] - gt_disp[scored]).astype(np.float32))
        if seconds is not None:
            self.seconds.append(seconds)

    def confidence_bins(self) -> list[dict[str, float]]:
        """Rows per confidence bin [lo, hi): pixel count and disparity-error median and quartiles (px)."""
        conf = np.concatenate(self.conf) if self.conf else np.zeros(0, np.float32)
        err = np.concatenate(self.err) if self.err else np.zeros(0, np.float32)
        n_bins = int(round(1.0 / self.bin_width))
        idx = np.minimum((conf / self.bin_width).astype(np.int64), n_bins - 1)
        rows = []
        for b in range(n_bins):
            e = err[idx == b]
            q1, med, q3 = np.percentile(e, [25, 50, 75]) if len(e) else (np.nan, np.nan, np.nan)
            rows.append({"confidence_lo": round(b * self.bin_width, 6), "confidence_hi": round((b + 1) * self.bin_width, 6),
                         "pixels": int(len(e)), "error_q1": float(q1), "error_median": float(med),
                         "error_q3": float(q3)})  # fmt: skip
        return rows

    def spearman(self) -> float:
        """Spearman's rank correlation between confidence and disparity error (negative: confidence
        falls as the error grows, the paper's finding); NaN with fewer than 3 pixels."""
        conf = np.concatenate(self.conf) if self.conf else np.zeros(0)
        err = np.concatenate(self.err) if self.err else np.zeros(0)
        if len(conf) < 3 or np.all(conf == conf[0]) or np.all(err == err[0]):
            return float("nan")
        return float(spearmanr(conf, err).statistic)

    def result(self) -> dict[str, Any]:
        """Metrics: ``epe``, ``d1`` (all valid pixels), ``absrel``/``silog``/``rmse`` per subset, and
        ``confidence.spearman``, ``seconds_per_frame``, pixel counts."""
        m = self.depth.result()
        return {
            "epe": m["epe"]["all"],
            "d1": m["d1"]["all"],
            "epe_subsets": m["epe"],
            "d1_subsets": m["d1"],
            "absrel": m["absrel"],
            "silog": m["silog"],
            "rmse": m["rmse"],
            "confidence": {"spearman": self.spearman(), "pixels": int(sum(len(c) for c in self.conf))},
            "seconds_per_frame": float(np.mean(self.seconds)) if self.seconds else float("nan"),
            "counts": m["counts"],
        }


def trivial_disparity_priors(gt_disparities: list[np.ndarray]) -> tuple[float, np.ndarray]:
    """Two trivial predictors fitted on training GT disparity maps ((H, W) px, 0 = none):
    the median of all valid values, and the per-image-row median (rows counted from the top; rows
    with no data take the overall median). They are the baselines a trained network must beat."""
    values = np.concatenate([d[d > 0] for d in gt_disparities]) if gt_disparities else np.zeros(0)
    overall = float(np.median(values)) if len(values) else 0.0
    height = max((d.shape[0] for d in gt_disparities), default=0)
    rows = np.full(height, overall, np.float32)
    for r in range(height):
        v = np.concatenate([d[r][d[r] > 0] for d in gt_disparities if d.shape[0] > r])
        if len(v):
            rows[r] = np.median(v)
    return overall, rows
