"""Stereo evaluation: disparity and depth errors on all / foreground / far-foreground pixels, and the
confidence analysis of the paper's Fig. 5 (disparity error per 5 % confidence bin, Spearman's rho).

Ground truth is the projected sparse LiDAR depth (the real measurement) unless the caller passes the
completed depth. Foreground pixels for the confidence analysis are those of the evaluated class group.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.eval.depth import D1_ABS_PX, D1_REL, FAR_DEPTH, DepthMetricAccumulator
from pipeline.geometry.frames import depth_to_disparity, disparity_to_depth

CONFIDENCE_BIN = 0.05
#: Depth band edges (m) of the per-band confidence analysis: 0-20, 20-40, 40+ m.
DISTANCE_BANDS = (20.0, 40.0)
#: Bins holding less than this fraction of the pixels are left out of the monotonicity check.
MIN_BIN_FRACTION = 0.01


def band_names(edges: tuple[float, ...] | list[float]) -> list[str]:
    """``[20, 40]`` -> ``["0-20m", "20-40m", "40+m"]``."""
    lows = [0.0, *edges]
    names = [f"{lo:g}-{hi:g}m" for lo, hi in zip(lows[:-1], edges, strict=True)]
    return [*names, f"{lows[-1]:g}+m"]


def _bins(conf: np.ndarray, err: np.ndarray, bin_width: float) -> list[dict[str, float]]:
    n_bins = int(round(1.0 / bin_width))
    idx = np.minimum((conf / bin_width).astype(np.int64), n_bins - 1)
    rows = []
    for b in range(n_bins):
        e = err[idx == b]
        q1, med, q3 = np.percentile(e, [25, 50, 75]) if len(e) else (np.nan, np.nan, np.nan)
        rows.append({"confidence_lo": round(b * bin_width, 6), "confidence_hi": round((b + 1) * bin_width, 6),
                     "pixels": int(len(e)), "error_q1": float(q1), "error_median": float(med),
                     "error_q3": float(q3)})  # fmt: skip
    return rows


def average_ranks(x: np.ndarray) -> np.ndarray:
    """(N,) values -> (N,) float64 ranks 1..N, tied values sharing their mean rank (``scipy.stats.rankdata``'s
    ``average``)."""
    x = np.asarray(x).ravel()
    order = np.argsort(x, kind="mergesort")
    first = np.r_[True, x[order][1:] != x[order][:-1]]  # the first of each run of equal sorted values
    starts = np.flatnonzero(first)
    ends = np.r_[starts[1:], len(x)]
    ranks = np.empty(len(x))
    ranks[order] = ((starts + ends + 1) / 2.0)[np.cumsum(first) - 1]
    return ranks


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two (N,) arrays: Pearson's of their average ranks (as
    ``scipy.stats.spearmanr``); NaN for fewer than 3 values, a constant array or a non-finite value."""
    a, b = np.asarray(a, np.float64).ravel(), np.asarray(b, np.float64).ravel()
    if len(a) < 3 or not (np.isfinite(a).all() and np.isfinite(b).all()) or np.all(a == a[0]) or np.all(b == b[0]):
        return float("nan")
    return float(np.corrcoef(average_ranks(a), average_ranks(b))[0, 1])



def monotone_bins(rows: list[dict[str, float]], min_fraction: float = MIN_BIN_FRACTION) -> dict[str, Any]:
    """Whether the median error falls from bin to bin (confidence rising) over the bins holding at least
    ``min_fraction`` of the pixels; ``rises`` lists the ``confidence_lo`` of each bin whose median
    exceeds the previous populated bin's."""
    total = sum(r["pixels"] for r in rows)
    kept = [r for r in rows if total and r["pixels"] >= min_fraction * total]
    rises = [b["confidence_lo"] for a, b in zip(kept[:-1], kept[1:], strict=True)
             if b["error_median"] > a["error_median"]]  # fmt: skip
    return {"monotone": not rises, "bins_checked": len(kept), "rises_at": rises}


def confidence_summary(conf: np.ndarray, err: np.ndarray, bin_width: float) -> dict[str, Any]:
    """Spearman, pixel count, fraction of pixels above 0.5 confidence, the monotonicity check of
    :func:`monotone_bins` and the per-bin medians, for 1-D confidences and absolute errors (px)."""
    rows = _bins(conf, err, bin_width)
    return {"spearman": spearman(conf, err), "pixels": int(len(conf)),
            "fraction_above_half": float(np.mean(conf > 0.5)) if len(conf) else float("nan"),
            "median_error_falls": monotone_bins(rows),
            "error_median_per_bin": [r["error_median"] for r in rows if r["pixels"]],
            "pixels_per_bin": [r["pixels"] for r in rows if r["pixels"]]}  # fmt: skip


def _concat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, np.float32)


class StereoEvaluator:
    """Accumulates one class group's stereo errors frame by frame.

    ``far_depth`` (m) splits the foreground into ``fg`` / ``fg_far``; ``d1_abs_px``/``d1_rel`` the D1
    outlier thresholds; ``bin_width`` the confidence bins; ``bands`` the depth band edges (m) of the
    per-band confidence analysis (GT depth of the pixel)."""

    def __init__(self, far_depth: float = FAR_DEPTH, bin_width: float = CONFIDENCE_BIN,
                 d1_abs_px: float = D1_ABS_PX, d1_rel: float = D1_REL,
                 bands: tuple[float, ...] | list[float] = DISTANCE_BANDS) -> None:  # fmt: skip
        self.depth = DepthMetricAccumulator(far_depth=far_depth, with_disparity=True, d1_abs_px=d1_abs_px,
                                            d1_rel=d1_rel)  # fmt: skip
        self.bin_width = bin_width
        self.bands = tuple(float(b) for b in bands)
        if list(self.bands) != sorted(set(self.bands)) or any(b <= 0 for b in self.bands):
            raise ValueError(f"distance bands must be increasing positive depths, got {bands}")
        self.conf: list[np.ndarray] = []
        self.err: list[np.ndarray] = []
        self.gt_z: list[np.ndarray] = []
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
        self.gt_z.append(gt_depth[scored].astype(np.float32))
        if seconds is not None:
            self.seconds.append(seconds)

    def _pooled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Confidence, absolute disparity error (px) and GT depth (m) of every scored pixel."""
        return _concat(self.conf), _concat(self.err), _concat(self.gt_z)

    def confidence_bins(self) -> list[dict[str, float]]:
        """Rows per confidence bin [lo, hi): pixel count and disparity-error median and quartiles (px)."""
        conf, err, _ = self._pooled()
        return _bins(conf, err, self.bin_width)

    def spearman(self) -> float:
        """Spearman's rank correlation between confidence and disparity error (negative: confidence
        falls as the error grows, the paper's finding); NaN with fewer than 3 pixels."""
        conf, err, _ = self._pooled()
        return spearman(conf, err)

    def confidence_by_band(self) -> dict[str, dict[str, Any]]:
        """:func:`confidence_summary` of the foreground pixels whose GT depth lies in each band."""
        conf, err, z = self._pooled()
        edges = [0.0, *self.bands, np.inf]
        out = {}
        for name, lo, hi in zip(band_names(self.bands), edges[:-1], edges[1:], strict=True):
            sel = (z >= lo) & (z < hi)
            out[name] = confidence_summary(conf[sel], err[sel], self.bin_width)
        return out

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
            "confidence": {**confidence_summary(*self._pooled()[:2], self.bin_width), "bands": self.confidence_by_band()},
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
