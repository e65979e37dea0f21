"""Write the report folder: ``report.md`` (every table, the experiments, the figures), one CSV per table,
``experiments.csv`` (each experiment's name, rev, seed and the params in which they differ), PNG figures and,
where the experiments hold GT-depth runs, the depth-error budget (``budget.json``, ``fig_budget.png``).

Each table row names the experiments (and seeds) it pools and the params that set it apart, so every
cell can be traced to ``dvc exp show`` and the params it ran with. Whatever is absent (no detection
metrics yet, no confidence bins) is skipped and the report says so.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pipeline.report.budget import budget_figure, budget_markdown, budget_rows, budget_summary
from pipeline.report.experiments import Experiment
from pipeline.report.figures import confidence_boxplot, pr_curves
from pipeline.report.scenes import SceneInputs, scene_figures
from pipeline.report.tables import build_tables, params_frame

BUDGET_JSON = "budget.json"  # the depth-error budget's numbers (with clouds.source=depth experiments)
BUDGET_FIGURE = "fig_budget.png"


def _stereo_bins(exp: Experiment, plots_dir: Path | None) -> dict[str, list[dict[str, Any]]]:
    """{group: confidence bins} from stereo.json (every group), else the plots CSVs."""
    stereo = exp.metric_file("stereo.json") or {}
    out: dict[str, list[dict[str, Any]]] = {}
    groups = stereo.get("groups") if isinstance(stereo.get("groups"), dict) else {}
    for group, metrics in (groups or {}).items():
        bins = (metrics.get("confidence") or {}).get("bins") if isinstance(metrics, dict) else None
        if bins:
            out[str(group)] = list(bins)
    if not out and (stereo.get("confidence") or {}).get("bins"):
        out[str(stereo.get("group", "stereo"))] = list(stereo["confidence"]["bins"])
    if not out and plots_dir is not None:
        for path in sorted((plots_dir / "stereo").glob("confidence_*.csv")):
            with path.open() as f:
                out[path.stem.removeprefix("confidence_")] = list(csv.DictReader(f))
    return out


def _pr_inputs(exp: Experiment, plots_dir: Path | None) -> dict[str, tuple[Any, Any]]:
    """{class: (curves or None, pr rows or None)} from detection.json, else the plots files."""
    det = exp.metric_file("detection.json") or {}
    curves = det.get("curves") if isinstance(det.get("curves"), dict) else {}
    out: dict[str, tuple[Any, Any]] = {str(c): (v, None) for c, v in (curves or {}).items()}
    if not out and plots_dir is not None:
        for path in sorted((plots_dir / "detection").glob("pr_*.json")):
            out[path.stem.removeprefix("pr_")] = (None, json.loads(path.read_text()))
    return out


def write_report(exps: Sequence[Experiment], out_dir: str | Path, figures_of: Experiment | None = None,
                 plots_dir: str | Path | None = None, scenes: SceneInputs | None = None) -> dict[str, Any]:  # fmt: skip
    """Write the report of ``exps`` into ``out_dir`` (replaced); figures of ``figures_of`` (default the first
    experiment), reading plot files from ``plots_dir`` where its metrics lack them, and the per-frame figures
    (BEV views, the depth comparison) from the stores of ``scenes``. Returns a summary."""
    out = Path(out_dir)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    plots = Path(plots_dir) if plots_dir is not None else None
    summary: dict[str, Any] = {"experiments": [e.name for e in exps], "tables": [], "skipped": {}, "figures": []}
    md = ["# Report", "", f"{len(exps)} experiment(s): " + (", ".join(e.name for e in exps) or "none"), ""]
    for table in build_tables(exps):
        if table.skipped:
            summary["skipped"][table.spec.key] = table.skipped
            md += [f"### {table.spec.title}", "", f"Skipped: {table.skipped}.", ""]
            continue
        table.frame.to_csv(out / f"{table.spec.key}.csv")
        summary["tables"].append(table.spec.key)
        md += [table.markdown, f"CSV: `{table.spec.key}.csv`", ""]
    budget = budget_rows(exps)
    if budget:  # the depth-error budget: its metrics file, its table and its plot
        (out / BUDGET_JSON).write_text(json.dumps(budget_summary(budget), indent=1) + "\n")
        summary["tables"].append("budget")
        md += [budget_markdown(budget), f"Metrics: `{BUDGET_JSON}`", ""]
    frame = params_frame(exps)
    frame.to_csv(out / "experiments.csv", index=False)
    md += ["### Experiments", "", "Name, revision, seed and the params in which the experiments differ: "
           "`experiments.csv`.", ""]  # fmt: skip
    figures: list[str] = []
    source = figures_of or (exps[0] if exps else None)
    if source is not None:
        for group, bins in _stereo_bins(source, plots).items():
            name = f"fig5_confidence_{group}.png"
            if confidence_boxplot(bins, out / name, f"Disparity error per confidence bin ({group}, val)"):
                figures.append(name)
        for cls, (curves, rows) in _pr_inputs(source, plots).items():
            name = f"pr_{cls}.png"
            if pr_curves(cls, curves, rows, out / name):
                figures.append(name)
    if budget and budget_figure(budget, out / BUDGET_FIGURE):
        figures.append(BUDGET_FIGURE)
    if scenes is not None:
        more, why = scene_figures(scenes, out)
        figures += more
        summary["skipped"].update(why)
    if not any(f.startswith("fig5") for f in figures):
        summary["skipped"]["fig5"] = "no confidence bins (stereo.json or plots) with pixels"
    if not any(f.startswith("pr_") for f in figures):
        summary["skipped"]["pr_curves"] = "no precision-recall curves (detection.json curves or plots)"
    summary["figures"] = figures
    md += ["### Figures", ""]
    md += [f"![{f}]({f})" for f in figures] or ["None available."]
    md += [f"- skipped {k}: {v}" for k, v in summary["skipped"].items()
           if k in ("fig5", "pr_curves") or k.startswith(("bev", "fig1"))]  # fmt: skip
    (out / "report.md").write_text("\n".join(md).rstrip() + "\n")
    return summary
