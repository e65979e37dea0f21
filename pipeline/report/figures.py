"""Figures rendered offline to PNG with matplotlib's Agg backend (no display, no network).

* :func:`confidence_boxplot` -- the paper's Fig. 5: disparity error (px) per 5 % confidence bin, one box
  per bin from the quartiles that stage infer_stereo records (``stereo.json``'s ``confidence.bins`` or
  ``data/plots/stereo/confidence_<group>.csv``: ``error_q1``, ``error_median``, ``error_q3``). Only the
  quartiles are recorded, so the whiskers span the box (no 1.5 IQR whiskers, no outliers).
* :func:`pr_curves` -- precision against recall (41 recall positions) of the KITTI evaluation, from
  ``detection.json``'s ``curves`` when present, else the rows of ``data/plots/detection/pr_<class>.json``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # before pyplot: render to files only

import matplotlib.pyplot as plt  # noqa: E402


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
