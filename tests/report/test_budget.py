"""The depth-error budget: noisy GT-depth runs become points at sigma * sqrt(2/pi) px, the network and SGBM
references sit at their measured far-car EPE, other recipes stay out, and the gap table holds none of it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from pipeline.report.budget import budget_figure, budget_markdown, budget_of, budget_rows, budget_summary
from pipeline.report.experiments import Experiment
from pipeline.report.tables import TABLES, build_table
from pipeline.report.write import write_report
from tests.report.test_report_tables import detection, params


def _stereo() -> dict[str, Any]:
    car = {"group": "car", "epe_subsets": {"all": 2.5, "fg": 3.0, "fg_far": 4.0},
           "baselines": {"sgbm": {"epe_subsets": {"all": 2.7, "fg": 3.1, "fg_far": 2.0}}}}  # fmt: skip
    return {**car, "groups": {"car": car}}


def _exp(name: str, base: float, source: str = "stereo", noise: str = "none", sigma: float = 0.0,
         seed: int = 0, **detector: Any) -> Experiment:  # fmt: skip
    p = params("none", seed)
    p["clouds"] = {"source": source, "depth_noise": noise, "depth_noise_px": sigma}
    p["detector"].update({"sampling": "pointrcnn", **detector})
    return Experiment(name, "r", p, {"m/detection.json": detection(base), "m/stereo.json": _stereo()})


def experiments() -> list[Experiment]:
    return [
        _exp("depth-s0", 60.0, "depth"),
        _exp("obj050", 40.0, "depth", "object", 0.5),
        _exp("obj200", 10.0, "depth", "object", 2.0),
        _exp("obj200-s1", 14.0, "depth", "object", 2.0, seed=1),
        _exp("pix100", 50.0, "depth", "pixel", 1.0),
        _exp("main", 8.0),
        _exp("sgbm-s0", 18.0, "sgbm"),
        _exp("lidar-s0", 80.0, "lidar"),
        _exp("halffar-s0", 7.0, sampling="half_far"),  # another detector recipe: not a reference
        _refined(_exp("conf070", 12.0)),  # a refinement option's run: not a reference either
        _refined(_exp("sgbmconf", 20.0, "sgbm")),
    ]


def _refined(exp: Experiment) -> Experiment:
    exp.params["clouds"]["min_confidence"] = 0.7
    return exp


def test_points_sit_at_the_noises_expected_epe_and_the_references_at_their_far_car_epe() -> None:
    rows = budget_rows(experiments())
    assert [(r.kind, r.sigma_px) for r in rows] == [("none", 0.0), ("pixel", 1.0), ("object", 0.5), ("object", 2.0),
                                                    ("stereo", None), ("sgbm", None)]  # fmt: skip
    by = {(r.kind, r.sigma_px): r for r in rows}
    assert by[("none", 0.0)].epe_px == 0.0
    assert by[("object", 0.5)].epe_px == pytest.approx(0.5 * 0.7978845608)  # E|N(0, 0.25)|
    assert by[("pixel", 1.0)].epe_px == pytest.approx(math.sqrt(2 / math.pi))
    seeds = by[("object", 2.0)]  # two seeds pooled: mean and sample sd; AP3D@0.5 = loose + 20, R40 + 1
    assert seeds.ap["AP3D@0.5"] == pytest.approx(12.0 + 21) and seeds.ap_sd["AP3D@0.5"] == pytest.approx(math.sqrt(8))
    assert seeds.ap["AP3D@0.7"] == pytest.approx(13.0) and seeds.experiments == ["obj200", "obj200-s1"]
    assert (by[("stereo", None)].epe_px, by[("stereo", None)].epe_all_px) == (4.0, 3.0)
    assert (by[("sgbm", None)].epe_px, by[("sgbm", None)].epe_all_px) == (2.0, 3.1)
    assert by[("stereo", None)].experiments == ["main"]  # halffar-s0 is another recipe, LiDAR no reference
    assert by[("sgbm", None)].experiments == ["sgbm-s0"]  # conf070 and sgbmconf hold a refinement option
    assert budget_rows([e for e in experiments() if e.param("clouds.source") != "depth"]) == []


def test_summary_round_trips_and_the_table_and_figure_are_written(tmp_path: Path) -> None:
    rows = budget_rows(experiments())
    summary = json.loads(json.dumps(budget_summary(rows)))
    assert len(summary["points"]) == 4 and [r["label"] for r in summary["references"]] == ["our stereo network",
                                                                                            "OpenCV SGBM"]
    assert budget_of(summary) == rows
    md = budget_markdown(rows)
    assert "| GT disparity + object noise | 2.00 | 1.60 | 33.00 ± 2.83 | 13.00 ± 2.83 | obj200 obj200-s1 |" in md
    assert "| OpenCV SGBM | - | 2.00 (3.10 all car pixels) | 39.00 | 19.00 | sgbm-s0 |" in md
    assert budget_figure(rows, tmp_path / "b.png") and (tmp_path / "b.png").stat().st_size > 10_000
    assert not budget_figure([r for r in rows if r.kind in ("stereo", "sgbm")], tmp_path / "none.png")
    assert not (tmp_path / "none.png").exists()


def test_the_gap_table_leaves_noisy_depth_out_and_the_report_writes_the_budget(tmp_path: Path) -> None:
    exps = experiments()
    gap = build_table(next(t for t in TABLES if t.key == "table_gap"), exps)
    names = set(gap.frame["experiments"].str.cat(sep=" ").split())
    assert "depth-s0" in names and not names & {"obj050", "obj200", "pix100"}
    assert "noise left out" in gap.markdown
    ii = build_table(next(t for t in TABLES if t.key == "table_ii"), exps).frame  # Table II names the noise
    assert "+ confidence (CG-Stereo), clouds: completed GT depth (a perfect stereo network) + object noise of 0.5 px" in ii.index
    summary = write_report(exps, tmp_path / "report")
    assert "budget" in summary["tables"] and "fig_budget.png" in summary["figures"]
    written = json.loads((tmp_path / "report" / "budget.json").read_text())
    assert [p["sigma_px"] for p in written["points"]] == [0.0, 1.0, 0.5, 2.0]
    assert "depth-error budget" in (tmp_path / "report" / "report.md").read_text()
    plain = write_report([e for e in exps if e.param("clouds.source") != "depth"], tmp_path / "plain")
    assert "budget" not in plain["tables"] and not (tmp_path / "plain" / "budget.json").exists()
