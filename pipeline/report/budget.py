"""The depth-error budget: how good must disparity be, at this resolution, for the detector to work?

Each point is one detector recipe trained and run on the completed ground-truth disparity with noise of a
known size added (``clouds.source=depth``, ``clouds.depth_noise`` = ``pixel``: independent Gaussian per
pixel, or ``object``: one Gaussian offset per object instance, the same for all its pixels;
``clouds.depth_noise_px`` = its standard deviation sigma, px). The noise-free run is sigma 0. Its x value
is the car-pixel EPE that noise gives, E|N(0, sigma^2)| = sigma * sqrt(2 / pi) px: the same at every depth
and for both models (an object's pixels share one draw, and the objects' draws are independent). The
references are the runs whose clouds come from a disparity estimate (the network, ``clouds.source=stereo``;
OpenCV SGBM, ``clouds.source=sgbm``), placed at their measured EPE on car pixels (``stereo.json``: GT-mask
pixels of the car group against the projected LiDAR, val) beyond ``stereo_eval.far_depth`` (20 m, where most
moderate val cars lie and where a pixel costs the most depth) and, beside it, over every car pixel.

:func:`budget_rows` reads the experiments, :func:`budget_summary` is the metrics file
(``budget.json`` of the report), :func:`budget_figure` the plot (``fig_budget.png``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # before pyplot: render to files only

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.report.experiments import Experiment, row_params  # noqa: E402
from pipeline.report.tables import (  # noqa: E402
    FULL_METHOD,
    ablation_label,
    ap,
    car_stereo,
    depth_noise,
    refinement,
    source_of,
)

#: E|N(0, 1)|: the mean absolute value of a standard Gaussian, sqrt(2 / pi)
MEAN_ABS_GAUSSIAN = math.sqrt(2.0 / math.pi)
#: the AP columns of the budget (Car, moderate, R40): {label: (setting, metric)}
AP_COLUMNS = {"AP3D@0.5": ("loose", "3d"), "AP3D@0.7": ("strict", "3d")}
REFERENCES = {"stereo": "our stereo network", "sgbm": "OpenCV SGBM"}
MODELS = ("pixel", "object")
#: the params the budget's rows may differ in (besides the seed): what the clouds are made of
CLOUD_KEYS = ("clouds.source", "clouds.depth_noise", "clouds.depth_noise_px")


@dataclass(frozen=True)
class BudgetRow:
    """One point of the curve (``kind`` = ``pixel`` | ``object`` | ``none``: the noise-free GT depth) or one
    reference (``kind`` = ``stereo`` | ``sgbm``). ``epe_px``: the x value (see the module docstring);
    ``epe_all_px``: the reference's EPE over every car pixel (None for the noise points, where it is
    ``epe_px``); APs in percent (mean over the seeds pooled), ``experiments`` the runs behind them."""

    kind: str
    sigma_px: float | None
    epe_px: float | None
    epe_all_px: float | None
    ap: dict[str, float | None]
    ap_sd: dict[str, float | None]
    experiments: list[str]


def noise_of(exp: Experiment) -> tuple[str, float]:
    """``(model, sigma_px)`` of a ``clouds.source=depth`` experiment; ``("none", 0.0)`` without noise."""
    model = depth_noise(exp)
    sigma = float(exp.param("clouds.depth_noise_px") or 0.0)
    return ("none", 0.0) if model == "none" or sigma <= 0 else (model, sigma)


def _setting(exp: Experiment) -> dict[str, Any]:
    return {k: v for k, v in row_params(exp) if k not in CLOUD_KEYS}


def same_recipe(a: Experiment, b: Experiment) -> bool:
    """True when ``a`` and ``b`` ran with the same params but the clouds' (:data:`CLOUD_KEYS`) and the seed;
    a key that only one of them holds (a knob added after the other ran) is no difference."""
    mine, theirs = _setting(a), _setting(b)
    return all(theirs[k] == v for k, v in mine.items() if k in theirs)


def _car_ap(exp: Experiment, setting: str, metric: str) -> float | None:
    return ap(exp, "Car", setting, metric, "R40", "moderate")


def _pooled(kind: str, sigma: float | None, epe: float | None, epe_all: float | None,
            members: Sequence[Experiment]) -> BudgetRow:  # fmt: skip
    means: dict[str, float | None] = {}
    sds: dict[str, float | None] = {}
    for label, (setting, metric) in AP_COLUMNS.items():
        xs = np.array([v for e in members if (v := _car_ap(e, setting, metric)) is not None], dtype=float)
        means[label] = float(xs.mean()) if len(xs) else None
        sds[label] = float(xs.std(ddof=1)) if len(xs) > 1 else None
    return BudgetRow(kind, sigma, epe, epe_all, means, sds, [e.name for e in members])


def budget_rows(exps: Sequence[Experiment]) -> list[BudgetRow]:
    """The curve's points (noise-free first, then each model by sigma) and the references (the network's
    full-method runs with learned masks, SGBM's; never a run with a refinement option), from ``exps``: those with Car detection metrics and the
    recipe of the noise-free depth run (:func:`same_recipe`), seeds of one setting pooled. [] when there is no ``clouds.source=depth`` experiment."""
    scored = [e for e in exps if _car_ap(e, "loose", "3d") is not None]
    depth = [e for e in scored if source_of(e) == "depth"]
    if not depth:
        return []
    anchor = next((e for e in depth if noise_of(e) == ("none", 0.0)), depth[0])
    scored = [e for e in scored if same_recipe(anchor, e)]  # one detector recipe: the clouds the one difference
    depth = [e for e in scored if source_of(e) == "depth"]
    points: dict[tuple[str, float], list[Experiment]] = {}
    for e in depth:
        points.setdefault(noise_of(e), []).append(e)
    order = {m: i for i, m in enumerate(("none", *MODELS))}
    rows = [_pooled(model, sigma, sigma * MEAN_ABS_GAUSSIAN, None, members)
            for (model, sigma), members in sorted(points.items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][1]))]
    for source in REFERENCES:
        members = [e for e in scored if source_of(e) == source and not refinement(e)
                   and (source != "stereo" or (ablation_label(e) == FULL_METHOD
                                               and e.param("masks.name") in (None, "learned")))]  # fmt: skip
        if not members:
            continue
        stereo = car_stereo(members[0])
        tree = stereo if source == "stereo" else ((stereo or {}).get("baselines") or {}).get("sgbm")
        epe = (tree or {}).get("epe_subsets") or {}
        far, every = epe.get("fg_far"), epe.get("fg")
        rows.append(_pooled(source, None, None if far is None else float(far), None if every is None else float(every),
                            members))  # fmt: skip
    return rows


def budget_summary(rows: Sequence[BudgetRow]) -> dict[str, Any]:
    """The metrics file of the budget: the points, the references and what each number is."""
    return {
        "what": "Car moderate AP (R40, val) of one detector recipe on the completed GT disparity with noise of "
                "a known size, against the car-pixel EPE that noise gives (sigma * sqrt(2/pi)); references at "
                "their measured EPE on car pixels beyond stereo_eval.far_depth (epe_px) and on every car pixel "
                "(epe_all_px), against projected LiDAR",
        "noise_models": {"pixel": "independent Gaussian per pixel", "object": "one Gaussian offset per instance",
                         "none": "the noise-free completed GT depth"},
        "points": [asdict(r) for r in rows if r.kind not in REFERENCES],
        "references": [asdict(r) | {"label": REFERENCES[r.kind]} for r in rows if r.kind in REFERENCES],
    }  # fmt: skip


MARKERS = {"pixel": ("o-", "#1f77b4"), "object": ("s-", "#d62728")}
REF_MARKERS = {"stereo": ("*", "#2ca02c"), "sgbm": ("D", "#9467bd")}


def budget_figure(rows: Sequence[BudgetRow], out: str | Path) -> bool:
    """AP3D@0.5 and @0.7 (one panel each) against car-pixel EPE: a curve per noise model (the noise-free
    point at 0 starts both), the references as markers at their EPE beyond 20 m (an open marker at their
    all-car-pixel EPE). Returns False (and writes nothing) without a curve point."""
    clean = [r for r in rows if r.kind == "none"]
    curves = {m: clean + sorted((r for r in rows if r.kind == m), key=lambda r: r.sigma_px or 0.0) for m in MODELS}
    if not any(r.kind in (*MODELS, "none") for r in rows):
        return False
    fig, axes = plt.subplots(1, len(AP_COLUMNS), figsize=(10, 3.8), dpi=120, sharex=True)
    for ax, label in zip(np.atleast_1d(axes), AP_COLUMNS, strict=True):
        for model, pts in curves.items():
            pts = [r for r in pts if r.ap[label] is not None and r.epe_px is not None]
            if len(pts) > (1 if clean else 0):
                style, colour = MARKERS[model]
                ax.plot([r.epe_px for r in pts], [r.ap[label] for r in pts], style, color=colour,
                        label=f"GT disparity + {model} noise")  # fmt: skip
        if clean and not any(len([r for r in curves[m] if r.kind == m]) for m in MODELS):
            ax.plot([0.0], [clean[0].ap[label]], "ko", label="GT disparity")
        for r in rows:
            if r.kind in REF_MARKERS and r.ap[label] is not None:
                marker, colour = REF_MARKERS[r.kind]
                if r.epe_px is not None:
                    ax.plot([r.epe_px], [r.ap[label]], marker, color=colour, markersize=11,
                            label=f"{REFERENCES[r.kind]} (EPE of car pixels > 20 m)")  # fmt: skip
                if r.epe_all_px is not None:
                    ax.plot([r.epe_all_px], [r.ap[label]], marker, color=colour, markersize=9, fillstyle="none",
                            label=f"{REFERENCES[r.kind]} (EPE of all car pixels)")  # fmt: skip
        ax.set_xlabel("car-pixel EPE (px)")
        ax.set_ylabel(f"Car moderate {label} R40 (%)")
        ax.set_ylim(bottom=0)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="upper right")
    fig.suptitle("The depth-error budget: the same detector on GT disparity with noise of a known size")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return True


def budget_markdown(rows: Sequence[BudgetRow]) -> str:
    """The budget as a Markdown table (one line per point and reference) with what the columns are."""
    head = ["clouds", "sigma (px)", "car-pixel EPE (px)", *AP_COLUMNS, "experiments"]
    lines = ["### The depth-error budget: car moderate AP (R40) against the EPE of the disparity, val", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip

    def cell(v: float | None, sd: float | None = None) -> str:
        return "-" if v is None else f"{v:.2f}" + (f" ± {sd:.2f}" if sd is not None else "")

    for r in rows:
        name = (REFERENCES[r.kind] if r.kind in REFERENCES else
                "GT disparity" if r.kind == "none" else f"GT disparity + {r.kind} noise")  # fmt: skip
        epe = cell(r.epe_px) + (f" ({cell(r.epe_all_px)} all car pixels)" if r.epe_all_px is not None else "")
        lines.append("| " + " | ".join([name, cell(r.sigma_px), epe, *(cell(r.ap[c], r.ap_sd[c]) for c in AP_COLUMNS),
                                        " ".join(r.experiments)]) + " |")  # fmt: skip
    notes = ["pixel noise: independent Gaussian per pixel; object noise: one Gaussian offset per object instance; "
             "their EPE is sigma * sqrt(2/pi), at every depth",
             "the network's and SGBM's EPE: measured on car pixels beyond 20 m against projected LiDAR "
             "(all car pixels in brackets)"]  # fmt: skip
    return "\n".join([*lines, "", *(f"- {n}" for n in notes)]) + "\n"


def budget_of(summary: Mapping[str, Any]) -> list[BudgetRow]:
    """The rows of a :func:`budget_summary` (a ``budget.json`` read back)."""
    keys = BudgetRow.__dataclass_fields__
    return [BudgetRow(**{k: v for k, v in r.items() if k in keys})
            for r in [*summary.get("points", []), *summary.get("references", [])]]  # fmt: skip
