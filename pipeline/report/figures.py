"""Figures rendered offline to PNG with matplotlib's Agg backend (no display, no network).

* :func:`confidence_boxplot` -- the paper's Fig. 5: disparity error (px) per 5 % confidence bin, one box
  per bin from the quartiles that stage infer_stereo records (``stereo.json``'s ``confidence.bins`` or
  ``data/plots/stereo/confidence_<group>.csv``: ``error_q1``, ``error_median``, ``error_q3``). Only the
  quartiles are recorded, so the whiskers span the box (no 1.5 IQR whiskers, no outliers).
* :func:`pr_curves` -- precision against recall (41 recall positions) of the KITTI evaluation, from
  ``detection.json``'s ``curves`` when present, else the rows of ``data/plots/detection/pr_<class>.json``.
* :func:`bev_view` -- a bird's-eye view of one frame: the clouds stage's points coloured by their stereo
  confidence, GT boxes red, detections green (x right, z forward, rect frame, metres).
* :func:`depth_comparison` -- the paper's Fig. 1: one car's points from two stereo models (single vs split
  decoders) side by side in BEV around its GT box, each panel with the share of its points inside the box.

These functions draw arrays; :mod:`pipeline.report.scenes` reads them from the stores.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # before pyplot: render to files only

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from pipeline.geometry.boxes import bev_corners, check_boxes, points_in_boxes  # noqa: E402

GT_COLOUR = "#e00000"  # ground-truth boxes
DET_COLOUR = "#00b400"  # detections
CONFIDENCE_CMAP = "viridis"  # points, by confidence in [0, 1]


def confidence_boxplot(bins: Sequence[Mapping[str, Any]], out: str | Path, title: str) -> bool:
    """Draw Fig. 5 from the per-bin quartiles; returns False (and writes nothing) when no bin has pixels.

    ``bins``: dicts with ``confidence_lo``, ``confidence_hi`` (in [0, 1]), ``pixels``, ``error_q1``,
    ``error_median``, ``error_q3`` (disparity error, px; None or empty for an empty bin).
    """
    stats, positions = [], []
    for b in bins:
        q1, med, q3 = (b.get(k) for k in ("error_q1", "error_median", "error_q3"))
        if not b.get("pixels") or q1 in (None, "") or med in (None, "") or q3 in (None, ""):
            continue
        q1, med, q3 = float(q1), float(med), float(q3)
        stats.append({"med": med, "q1": q1, "q3": q3, "whislo": q1, "whishi": q3, "fliers": [],
                      "label": f"{float(b['confidence_lo']):.2f}"})  # fmt: skip
        positions.append((float(b["confidence_lo"]) + float(b["confidence_hi"])) / 2)
    if not stats:
        return False
    width = min(hi - lo for lo, hi in zip(positions, positions[1:])) * 0.7 if len(positions) > 1 else 0.035
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=120)
    ax.bxp(stats, positions=positions, widths=width, showfliers=False, manage_ticks=False)
    ax.set_xlim(0, 1)
    ax.set_xlabel("confidence (bins of 0.05)")
    ax.set_ylabel("disparity error (px)")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return True


def _curve_rows(rows: Sequence[Mapping[str, float]]) -> dict[str, list[float]]:
    """``pr_<class>.json`` rows (recall, ``<metric>_<difficulty>_<setting>`` precision) -> columns."""
    return {k: [float(r[k]) for r in rows] for k in rows[0]} if rows else {}


def pr_curves(cls: str, curves: Mapping[str, Any] | None, rows: Sequence[Mapping[str, float]] | None,
              out: str | Path) -> bool:  # fmt: skip
    """Draw the 3D and BEV precision-recall curves (moderate, strict and loose) of ``cls``.

    ``curves``: ``detection.json``'s ``curves[cls]`` = ``[setting][metric][difficulty]`` -> 41 precisions
    at recall i / 40; else ``rows`` of ``pr_<cls>.json``. Returns False when neither holds a curve.
    """
    series: dict[str, list[float]] = {}
    if curves:
        for setting, per_metric in curves.items():
            for metric, per_diff in per_metric.items():
                for diff, values in per_diff.items():
                    series[f"{metric}_{diff}_{setting}"] = [float(v) for v in values]
    elif rows:
        series = {k: v for k, v in _curve_rows(rows).items() if k != "recall"}
    wanted = [k for k in ("3d_moderate_strict", "3d_moderate_loose", "bev_moderate_strict", "bev_moderate_loose")
              if k in series]  # fmt: skip
    if not wanted:
        return False
    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    for key in wanted:
        values = series[key]
        recall = [i / (len(values) - 1) for i in range(len(values))]
        metric, _, setting = key.split("_")
        ax.plot(recall, values, label=f"{metric.upper()} moderate, {setting}")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_title(f"{cls}: precision-recall (val)")
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return True


def _as_points(points: np.ndarray) -> np.ndarray:
    """(M, 3+) points -> (M, 3) float64 x, y, z; an empty array of any shape -> (0, 3)."""
    p = np.asarray(points, dtype=np.float64)
    if p.size == 0:
        return p.reshape(0, 3)
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"points must have shape (M, 3+), got {p.shape}")
    return p[:, :3]


def _draw_boxes(ax: Any, boxes: np.ndarray, colour: str, label: str, linewidth: float = 1.6) -> None:
    """Outline (N, 7) camera boxes in the BEV (x, z) plane, with a tick from the centre to the front face."""
    for i, corners in enumerate(bev_corners(boxes)):
        ax.add_patch(Polygon(corners, closed=True, fill=False, edgecolor=colour, linewidth=linewidth,
                             label=label if i == 0 else None))  # fmt: skip
        front = (corners[0] + corners[1]) / 2
        centre = corners.mean(axis=0)
        ax.plot([centre[0], front[0]], [centre[1], front[1]], color=colour, linewidth=linewidth)


def _extent(points: np.ndarray, boxes: Sequence[np.ndarray], margin: float) -> tuple[tuple[float, float], ...]:
    """((x_lo, x_hi), (z_lo, z_hi)) metres covering the boxes' corners and the central 98 % of the points."""
    xs: list[np.ndarray] = [c.reshape(-1, 2) for b in boxes if len(b) for c in [bev_corners(b)]]
    if len(points):
        lo, hi = np.percentile(points[:, [0, 2]], [1, 99], axis=0)
        xs.append(np.stack([lo, hi]))
    if not xs:
        return (-10.0, 10.0), (0.0, 20.0)
    allxz = np.concatenate(xs)
    x_lo, z_lo = allxz.min(axis=0) - margin
    x_hi, z_hi = allxz.max(axis=0) + margin
    return (float(x_lo), float(x_hi)), (float(max(z_lo, 0.0)), float(z_hi))


def bev_view(points: np.ndarray, confidence: np.ndarray, gt_boxes: np.ndarray, det_boxes: np.ndarray,
             out: str | Path, title: str, det_scores: np.ndarray | None = None,
             extent: tuple[tuple[float, float], tuple[float, float]] | None = None) -> bool:  # fmt: skip
    """Draw a bird's-eye view of one frame to ``out`` (PNG); False (nothing written) when it has no points
    and no boxes.

    ``points`` (M, 3+) rect frame, metres (x right, z forward; y is dropped); ``confidence`` (M,) in
    [0, 1], the colour of each point (viridis: 0 dark purple, 1 yellow); ``gt_boxes`` (G, 7) and
    ``det_boxes`` (D, 7) camera boxes ``(h, w, l, x, y, z, ry)`` (rect frame, bottom centre), drawn red
    and green; ``det_scores`` (D,) optional, written beside each detection. ``extent``: ``((x_lo, x_hi),
    (z_lo, z_hi))`` metres, default the boxes and the central 98 % of the points plus 2 m.
    """
    p = _as_points(points)
    conf = np.asarray(confidence, dtype=np.float64).reshape(-1)
    if len(conf) != len(p):
        raise ValueError(f"confidence has {len(conf)} values for {len(p)} points")
    gt, det = check_boxes(gt_boxes, "gt_boxes"), check_boxes(det_boxes, "det_boxes")
    if not len(p) and not len(gt) and not len(det):
        return False
    (x_lo, x_hi), (z_lo, z_hi) = extent or _extent(p, [gt, det], margin=2.0)
    width = 6.0
    height = float(np.clip(width * (z_hi - z_lo) / max(x_hi - x_lo, 1e-6), 3.0, 10.0))
    fig, ax = plt.subplots(figsize=(width + 1.2, height), dpi=120)
    scatter = ax.scatter(p[:, 0], p[:, 2], c=conf, cmap=CONFIDENCE_CMAP, vmin=0.0, vmax=1.0, s=1.5, linewidths=0)
    fig.colorbar(scatter, ax=ax, label="point confidence", fraction=0.04, pad=0.02)
    _draw_boxes(ax, gt, GT_COLOUR, "ground truth")
    _draw_boxes(ax, det, DET_COLOUR, "detection")
    if det_scores is not None:
        scores = np.asarray(det_scores, dtype=np.float64).reshape(-1)
        for box, score in zip(det, scores):
            ax.annotate(f"{score:.2f}", (box[3], box[5]), xytext=(4, 4), textcoords="offset points",
                        color=DET_COLOUR, fontsize=7)  # fmt: skip
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(z_lo, z_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, right)")
    ax.set_ylabel("z (m, forward)")
    ax.set_title(title, fontsize=9)
    if len(gt) or len(det):
        ax.legend(loc="upper right", fontsize=7)
    ax.grid(alpha=0.2)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return True


def depth_comparison(panels: Sequence[tuple[str, np.ndarray]], box: np.ndarray, out: str | Path, title: str,
                     margin: float = 4.0) -> list[float] | None:  # fmt: skip
    """Draw one car's points from several depth estimates side by side in BEV (the paper's Fig. 1).

    ``panels``: (label, points (M, 3+) rect frame, metres) per estimate, e.g. ``[("single decoder", a),
    ("split decoders", b)]``; ``box`` (7,) or (1, 7) the car's GT camera box (red). Each panel is zoomed
    to the box plus ``margin`` metres (points farther away are off the plot but counted) and titled with
    its share of points inside the box (its footprint widened by 0.3 m, the full height).

    Returns that share per panel, or None (nothing written) when no panel has a point.
    """
    gt = check_boxes(np.asarray(box, dtype=np.float64).reshape(-1, 7), "box")
    if len(gt) != 1:
        raise ValueError(f"depth_comparison draws one box, got {len(gt)}")
    clouds = [_as_points(pts) for _, pts in panels]
    if not panels or not any(len(c) for c in clouds):
        return None
    widened = gt.copy()
    widened[:, 1:3] += 0.6
    shares = [float(points_in_boxes(c, widened)[:, 0].mean()) if len(c) else 0.0 for c in clouds]
    corners = bev_corners(gt)[0]
    (x_lo, z_lo), (x_hi, z_hi) = corners.min(axis=0) - margin, corners.max(axis=0) + margin
    fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 4.2), dpi=120, squeeze=False)
    for ax, (label, _), cloud, share in zip(axes[0], panels, clouds, shares):
        ax.scatter(cloud[:, 0], cloud[:, 2], s=2.0, color="#1f4e9c", linewidths=0)
        _draw_boxes(ax, gt, GT_COLOUR, "ground truth")
        ax.set_xlim(float(x_lo), float(x_hi))
        ax.set_ylim(float(z_lo), float(z_hi))
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_title(f"{label}\n{len(cloud)} points, {100 * share:.0f} % in the box", fontsize=9)
        ax.grid(alpha=0.2)
    axes[0][0].set_ylabel("z (m, forward)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return shares
