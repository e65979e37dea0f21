"""Depth and disparity error metrics over the paper's pixel subsets.

Metrics (``pred``, ``gt`` > 0; depth in metres, disparity in pixels):

* ``absrel`` -- mean ``|pred - gt| / gt``;
* ``silog`` -- ``sqrt(mean(d^2) - mean(d)^2)``, ``d = ln(pred) - ln(gt)``, unscaled, as in the paper's
  ablation table (0.112 etc.);
* ``silog_kitti_x100`` -- the same times 100, the unit ("log(m) * 100") of the KITTI depth benchmark
  table. (The KITTI devkit computes it per image and averages images: use ``reduction="frames"``.)
* ``rmse`` -- ``sqrt(mean((pred - gt)^2))``, metres;
* ``epe`` -- mean ``|pred - gt|`` of disparity, pixels;
* ``d1`` -- KITTI 2015 D1 outlier *fraction* in [0, 1]: ``err > 3 px`` and ``err > 5 % of gt``.

Subsets (:data:`SUBSETS`): ``all`` valid pixels, ``fg`` foreground pixels, ``fg_far`` foreground pixels
whose GT depth exceeds ``far_depth`` (20 m in the paper). Ground truth is whatever depth the caller
passes: the projected sparse LiDAR depth (the real measurement, the default in the evaluation stage) or
the completed depth.

Exclusions are counted, never silent: a pixel of a subset without ground truth (gt <= 0) counts as
``no_gt``, one with ground truth but no usable prediction (pred <= 0 or not finite) as
``invalid_pred``; both are left out of the metric. An empty subset gives NaN with ``evaluated`` = 0.

Aggregation over a dataset (:class:`DepthMetricAccumulator`): ``reduction="pixels"`` pools every
pixel of every frame (sums of per-pixel terms, then the formula -- the convention of the ForeSeE/VNL
code the paper follows); ``reduction="frames"`` computes each frame's value and averages the frames
whose subset is not empty (the KITTI devkit's convention).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np

SUBSETS = ("all", "fg", "fg_far")
DEPTH_METRICS = ("absrel", "silog", "silog_kitti_x100", "rmse")
DISPARITY_METRICS = ("epe", "d1")
#: Foreground pixels deeper than this are the paper's reported "far" subset (metres).
FAR_DEPTH = 20.0
#: KITTI 2015 D1: a disparity is an outlier when its error exceeds both thresholds.
D1_ABS_PX = 3.0
D1_REL = 0.05

Reduction = Literal["pixels", "frames"]


def valid_pixels(
    pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, int, int]:
    """Which pixels of ``mask`` can be scored: ``(valid, n_no_gt, n_invalid_pred)``.

    ``valid``: bool map, ``mask & gt > 0 & pred > 0`` (both finite). ``n_no_gt``: pixels of ``mask``
    with gt <= 0 or not finite; ``n_invalid_pred``: pixels of ``mask`` with valid gt but pred <= 0 or
    not finite. ``mask`` None means every pixel. Arrays of one shape, any number of dimensions.
    """
    pred, gt = np.asarray(pred), np.asarray(gt)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction shape {pred.shape} differs from ground-truth shape {gt.shape}")
    region = np.ones(gt.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if region.shape != gt.shape:
        raise ValueError(f"mask shape {region.shape} differs from ground-truth shape {gt.shape}")
    with np.errstate(invalid="ignore"):
        has_gt = region & np.isfinite(gt) & (gt > 0)
        valid = has_gt & np.isfinite(pred) & (pred > 0)
    n_region, n_gt, n_valid = (int(np.count_nonzero(m)) for m in (region, has_gt, valid))
    return valid, n_region - n_gt, n_gt - n_valid


def _select(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float64 values of the pixels in ``mask``; ValueError if any of them cannot be scored."""
    valid, n_no_gt, n_bad = valid_pixels(pred, gt, mask)
    if n_no_gt or n_bad:
        raise ValueError(
            f"mask selects {n_no_gt} pixels with gt <= 0 and {n_bad} with pred <= 0 (or non-finite); "
            "restrict it with valid_pixels() and report those counts"
        )
    return np.asarray(pred)[valid].astype(np.float64), np.asarray(gt)[valid].astype(np.float64)


def _depth_sums(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Sufficient statistics ``[n, sum |e|/gt, sum d, sum d^2, sum e^2]`` of 1-D float64 values."""
    err = pred - gt
    d = np.log(pred) - np.log(gt)
    return np.array([pred.size, np.sum(np.abs(err) / gt), np.sum(d), np.sum(d * d), np.sum(err * err)])


def _depth_from_sums(s: np.ndarray) -> dict[str, float]:
    n = s[0]
    if n == 0:
        return {name: float("nan") for name in DEPTH_METRICS}
    # mean(d^2) - mean(d)^2 can round to a tiny negative value when every d is equal.
    si = float(np.sqrt(max(s[3] / n - (s[2] / n) ** 2, 0.0)))
    return {
        "absrel": float(s[1] / n),
        "silog": si,
        "silog_kitti_x100": 100.0 * si,
        "rmse": float(np.sqrt(s[4] / n)),
    }


def _disparity_sums(pred: np.ndarray, gt: np.ndarray, abs_px: float, rel: float) -> np.ndarray:
    """Sufficient statistics ``[n, sum |e|, number of D1 outliers]`` of 1-D float64 disparities."""
    err = np.abs(pred - gt)
    return np.array([pred.size, np.sum(err), np.count_nonzero((err > abs_px) & (err > rel * gt))])


def _disparity_from_sums(s: np.ndarray) -> dict[str, float]:
    if s[0] == 0:
        return {name: float("nan") for name in DISPARITY_METRICS}
    return {"epe": float(s[1] / s[0]), "d1": float(s[2] / s[0])}


def abs_rel(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
    """Mean absolute relative depth error over ``mask`` (every pixel must have gt > 0 and pred > 0)."""
    return _depth_from_sums(_depth_sums(*_select(pred, gt, mask)))["absrel"]


def silog(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
    """Unscaled scale-invariant log error ``sqrt(mean(d^2) - mean(d)^2)`` over ``mask``; NaN if empty."""
    return _depth_from_sums(_depth_sums(*_select(pred, gt, mask)))["silog"]


def silog_kitti_x100(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
    """:func:`silog` times 100, the KITTI depth benchmark's unit; NaN if empty."""
    return _depth_from_sums(_depth_sums(*_select(pred, gt, mask)))["silog_kitti_x100"]


def rmse(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
    """Root mean squared depth error over ``mask`` (metres); NaN if empty."""
    return _depth_from_sums(_depth_sums(*_select(pred, gt, mask)))["rmse"]


def epe(pred_disp: np.ndarray, gt_disp: np.ndarray, mask: np.ndarray) -> float:
    """Mean absolute disparity error (end-point error, pixels) over ``mask``; NaN if empty."""
    return _disparity_from_sums(_disparity_sums(*_select(pred_disp, gt_disp, mask), D1_ABS_PX, D1_REL))["epe"]


def d1(
    pred_disp: np.ndarray,
    gt_disp: np.ndarray,
    mask: np.ndarray,
    abs_px: float = D1_ABS_PX,
    rel: float = D1_REL,
) -> float:
    """KITTI 2015 D1 outlier fraction in [0, 1] over ``mask``: error > ``abs_px`` and > ``rel * gt``."""
    return _disparity_from_sums(_disparity_sums(*_select(pred_disp, gt_disp, mask), abs_px, rel))["d1"]


def _subset_masks(
    gt_depth: np.ndarray, foreground: np.ndarray, valid: np.ndarray | None, far_depth: float
) -> dict[str, np.ndarray]:
    region = np.ones(gt_depth.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    fg = region & (np.asarray(foreground) != 0)
    with np.errstate(invalid="ignore"):
        far = np.isfinite(gt_depth) & (gt_depth > far_depth)
    return {"all": region, "fg": fg, "fg_far": fg & far}


def _check_same_shape(reference: np.ndarray, **arrays: np.ndarray | None) -> None:
    for name, a in arrays.items():
        if a is not None and np.shape(a) != reference.shape:
            raise ValueError(f"{name} has shape {np.shape(a)}, expected {reference.shape} (gt_depth's)")


class DepthMetricAccumulator:
    """Collects depth (and disparity) error statistics frame by frame; :meth:`result` gives the metrics.

    ``far_depth``: GT depth (metres) above which a foreground pixel is in ``fg_far``.
    ``with_disparity``: whether every :meth:`add` gets disparity maps (then ``epe`` and ``d1`` are
    reported). ``d1_abs_px``, ``d1_rel``: the D1 thresholds (KITTI 2015: 3 px and 5 %).
    """

    def __init__(
        self,
        far_depth: float = FAR_DEPTH,
        with_disparity: bool = True,
        d1_abs_px: float = D1_ABS_PX,
        d1_rel: float = D1_REL,
    ) -> None:
        self.far_depth = float(far_depth)
        self.with_disparity = with_disparity
        self.d1_abs_px, self.d1_rel = float(d1_abs_px), float(d1_rel)
        # One entry per frame: family -> subset -> (sums, [no_gt, invalid_pred]).
        self._frames: list[dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]] = []

    def add(
        self,
        pred_depth: np.ndarray,
        gt_depth: np.ndarray,
        foreground: np.ndarray,
        *,
        pred_disparity: np.ndarray | None = None,
        gt_disparity: np.ndarray | None = None,
        valid: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """Add one frame; returns that frame's own metrics (the layout of :meth:`result`).

        Maps of one shape (usually (H, W)): ``pred_depth`` / ``gt_depth`` metres (0 = none),
        ``foreground`` bool or instance ids (non-zero = foreground), ``pred_disparity`` /
        ``gt_disparity`` pixels (0 = none), ``valid`` bool: the image region to score (e.g. the true
        image inside a padded array; None = everything).
        """
        gt_depth = np.asarray(gt_depth)
        _check_same_shape(
            gt_depth,
            pred_depth=pred_depth,
            foreground=foreground,
            valid=valid,
            pred_disparity=pred_disparity,
            gt_disparity=gt_disparity,
        )
        if self.with_disparity != (pred_disparity is not None and gt_disparity is not None):
            raise ValueError(
                "pass both pred_disparity and gt_disparity"
                if self.with_disparity
                else "this accumulator was made with with_disparity=False; pass no disparity maps"
            )
        subsets = _subset_masks(gt_depth, foreground, valid, self.far_depth)
        frame: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {"depth": {}, "disparity": {}}
        for name, mask in subsets.items():
            ok, n_no_gt, n_bad = valid_pixels(pred_depth, gt_depth, mask)
            p, g = np.asarray(pred_depth)[ok].astype(np.float64), gt_depth[ok].astype(np.float64)
            frame["depth"][name] = (_depth_sums(p, g), np.array([n_no_gt, n_bad]))
            if pred_disparity is not None and gt_disparity is not None:
                ok, n_no_gt, n_bad = valid_pixels(pred_disparity, gt_disparity, mask)
                p = np.asarray(pred_disparity)[ok].astype(np.float64)
                g = np.asarray(gt_disparity)[ok].astype(np.float64)
                sums = _disparity_sums(p, g, self.d1_abs_px, self.d1_rel)
                frame["disparity"][name] = (sums, np.array([n_no_gt, n_bad]))
        self._frames.append(frame)
        return self._summarise([frame], "pixels")

    def result(self, reduction: Reduction = "pixels") -> dict[str, Any]:
        """Metrics over every frame added so far.

        Returns ``{metric: {subset: float}}`` for ``absrel``, ``silog``, ``silog_kitti_x100``, ``rmse``
        (and ``epe``, ``d1`` with disparity), plus ``counts[family][subset]`` = ``{"evaluated",
        "no_gt", "invalid_pred", "frames"}`` (``family``: "depth" / "disparity"; ``frames``: frames
        whose subset had a scored pixel) and ``settings`` (reduction, thresholds, number of frames).
        """
        if reduction not in ("pixels", "frames"):
            raise ValueError(f"reduction must be 'pixels' or 'frames', got {reduction!r}")
        return self._summarise(self._frames, reduction)

    def _summarise(
        self, frames: list[dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]], reduction: str
    ) -> dict[str, Any]:
        families: list[tuple[str, tuple[str, ...], Callable[[np.ndarray], dict[str, float]]]] = [
            ("depth", DEPTH_METRICS, _depth_from_sums)
        ]
        if self.with_disparity:
            families.append(("disparity", DISPARITY_METRICS, _disparity_from_sums))
        out: dict[str, Any] = {}
        counts: dict[str, dict[str, dict[str, int]]] = {}
        for family, names, from_sums in families:
            counts[family] = {}
            for name in names:
                out[name] = {}
            for subset in SUBSETS:
                sums = [f[family][subset][0] for f in frames]
                excl = sum((f[family][subset][1] for f in frames), np.zeros(2))
                scored = [s for s in sums if s[0] > 0]
                if reduction == "pixels":
                    # With no frames at all, a zero count is all the sums need to say.
                    values = from_sums(np.sum(sums, axis=0) if sums else np.zeros(1))
                else:
                    per_frame = [from_sums(s) for s in scored]
                    values = {
                        n: float(np.mean([v[n] for v in per_frame])) if per_frame else float("nan")
                        for n in names
                    }
                for name in names:
                    out[name][subset] = values[name]
                counts[family][subset] = {
                    "evaluated": int(sum(s[0] for s in sums)),
                    "no_gt": int(excl[0]),
                    "invalid_pred": int(excl[1]),
                    "frames": len(scored),
                }
        out["counts"] = counts
        out["settings"] = {
            "reduction": reduction,
            "far_depth_m": self.far_depth,
            "d1_abs_px": self.d1_abs_px,
            "d1_rel": self.d1_rel,
            "n_frames": len(frames),
        }
        return out


def depth_metrics(
    pred_depth: np.ndarray,
    gt_depth: np.ndarray,
    foreground: np.ndarray,
    *,
    pred_disparity: np.ndarray | None = None,
    gt_disparity: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    far_depth: float = FAR_DEPTH,
) -> dict[str, Any]:
    """Every metric over the subsets ``all`` / ``fg`` / ``fg_far`` of one frame (or pooled arrays).

    Arguments as :meth:`DepthMetricAccumulator.add`; disparity metrics are included when both
    disparity maps are given. Returns ``{"absrel": {"all": .., "fg": .., "fg_far": ..}, "silog": ..,
    "silog_kitti_x100": .., "rmse": .., ["epe": .., "d1": ..], "counts": .., "settings": ..}``.
    """
    with_disp = pred_disparity is not None or gt_disparity is not None
    acc = DepthMetricAccumulator(far_depth=far_depth, with_disparity=with_disp)
    return acc.add(
        pred_depth,
        gt_depth,
        foreground,
        pred_disparity=pred_disparity,
        gt_disparity=gt_disparity,
        valid=valid,
    )
