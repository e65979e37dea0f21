"""The README is a guide of at most 350 lines whose results table is the one the metrics render; every study
under docs/experiments/ opens with its command, commit, machine and date; the README's links into docs/ resolve.
Pure and fast: files and the library only, no subprocess, no dvc."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pipeline.report.results import (
    BEGIN,
    END,
    budget_line,
    gap_table,
    load_budget,
    load_gap,
    load_metrics,
    results_block,
    results_table,
)

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# the committed report of the detection-gap experiments (docs/experiments/detection-gap.md says how it is made)
GAP_REPORT = "data/report_gap"
EXPERIMENTS = ROOT / "docs" / "experiments"
MAX_README_LINES = 350
# the fixed header of a study: these four lines, in this order, right after its title
HEADER = (
    re.compile(r"^- Command: \S.*$"),
    re.compile(r"^- Commit: .*`[0-9a-f]{7,40}`.*$"),
    re.compile(r"^- Machine: \S.*$"),
    re.compile(r"^- Date: \d{4}-\d{2}-\d{2}( to \d{4}-\d{2}-\d{2})?$"),
)
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _readme() -> str:
    return README.read_text()


def _studies() -> list[Path]:
    return sorted(p for p in EXPERIMENTS.glob("*.md") if p.name != "README.md")


def test_readme_is_at_most_350_lines() -> None:
    n = len(_readme().splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines; at most {MAX_README_LINES} (move narratives to docs/)"


def test_readme_results_block_is_the_rendered_table() -> None:
    text = _readme()
    assert text.count(BEGIN) == 1 and text.count(END) == 1, "README lacks the results markers"
    block = text[text.index(BEGIN) : text.index(END) + len(END)]
    gap = load_gap(ROOT / GAP_REPORT / "table_gap.csv")
    assert gap, f"{GAP_REPORT}/table_gap.csv is missing: the README states the default beside its bounds"
    budget = load_budget(ROOT / GAP_REPORT / "budget.json")
    assert block == results_block(load_metrics(ROOT / "data" / "metrics"), gap, f"{GAP_REPORT}/report.md", budget), (
        "README's results table is stale: paste results_block(load_metrics('data/metrics'), "
        f"load_gap('{GAP_REPORT}/table_gap.csv'), '{GAP_REPORT}/report.md', load_budget('{GAP_REPORT}/budget.json')) "
        "from pipeline.report.results between the markers"
    )


def test_budget_line_lists_each_noise_model_from_the_clean_point_and_the_references() -> None:
    def point(kind: str, sigma: float, a: float, b: float) -> dict[str, object]:
        return {"kind": kind, "sigma_px": sigma, "epe_px": sigma * 0.8, "ap": {"AP3D@0.5": a, "AP3D@0.7": b}}

    summary = {"points": [point("object", 2.0, 10.0, 1.0), point("none", 0.0, 66.0, 40.5), point("object", 0.5, 50.0, 20.0)],
               "references": [{"label": "OpenCV SGBM", "epe_px": 2.0, "ap": {"AP3D@0.5": 21.1, "AP3D@0.7": 6.9}}]}
    line = budget_line(summary, "r/budget.json")
    assert "object noise: 0.00 px 66.0 / 40.5, 0.40 px 50.0 / 20.0, 1.60 px 10.0 / 1.0" in line
    assert "pixel noise" not in line and "against OpenCV SGBM (2.00 px beyond 20 m) 21.1 / 6.9" in line
    assert budget_line(None, "x") == "" and budget_line({"points": []}, "x") == ""


def test_a_truncated_budget_json_is_an_error_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "budget.json").write_text('{"points": [')
    with pytest.raises(ValueError, match="budget.json: not a budget.json"):
        load_budget(tmp_path / "budget.json")
    assert load_budget(tmp_path / "absent.json") is None


def test_gap_table_states_the_share_of_the_upper_bound_and_the_missed_targets() -> None:
    def row(name: str, ap5: float, ap7: float, sd: str = "") -> dict[str, str]:
        return {"row": name, "source": "ours", "AP3D@0.5 moderate R40": str(ap5), "AP3D@0.5 moderate R40 sd": sd,
                "AP3D@0.7 moderate R40": str(ap7), "APBEV@0.5 moderate R40": "", "APBEV@0.7 moderate R40": "1.5",
                "experiments": f"{name[:5]}-s0"}  # fmt: skip

    rows = [row("LiDAR (upper bound)", 80.0, 60.0), row("our stereo network", 12.0, 2.0, "1.25")]
    table = gap_table(rows, "somewhere")
    assert "| our stereo network | 12.0 ± 1.2 (0.15x) | 2.0 (0.03x) | -- | 1.5 | our s-s0 |" in table
    assert "| LiDAR (upper bound) | 80.0 (1.00x) | 60.0 (1.00x) |" in table and "(somewhere)" in table
    assert "**missed**: AP3D@0.5 12.0 < 0.6x LiDAR; AP3D@0.7 2.0 < 0.3x LiDAR" in table
    met = gap_table([row("LiDAR (upper bound)", 80.0, 60.0), row("our stereo network (a=1)", 50.0, 20.0),
                     row("OpenCV SGBM (no training)", 30.0, 25.0)], "x")  # fmt: skip
    assert "targets (AP3D at least 0.6x LiDAR at IoU 0.5, 0.3x at 0.7): met" in met
    assert "- **the network loses to SGBM** on detection (AP3D@0.7 20.0 < 25.0)" in met
    won = gap_table([row("our stereo network", 50.0, 30.0), row("OpenCV SGBM (no training)", 30.0, 25.0)], "x")
    assert "the network's clouds beat SGBM's on detection" in won
    assert gap_table([], "x") == "" and "x LiDAR" not in gap_table([row("our stereo network", 1.0, 1.0)], "x")
    # a refinement option's row before the network's own: the targets and SGBM are read on the network's own
    refined = gap_table([row("LiDAR (upper bound)", 80.0, 60.0), row("our stereo network + an option", 50.0, 30.0),
                         row("our stereo network", 12.0, 2.0), row("OpenCV SGBM (no training)", 30.0, 25.0)], "x")  # fmt: skip
    assert "**missed**: AP3D@0.5 12.0 < 0.6x LiDAR" in refined and "AP3D@0.5 12.0 < 30.0" in refined


def test_committed_results_md_is_the_rendered_table() -> None:
    committed = (ROOT / "data" / "report" / "results.md").read_text()
    assert committed == results_table(load_metrics(ROOT / "data" / "metrics"))


def _metrics(net: float, sgbm: float) -> dict[str, object]:
    tree = {"epe_subsets": {"all": net, "fg": net, "fg_far": net}}
    base = {"epe_subsets": {"all": sgbm, "fg": sgbm, "fg_far": sgbm}}
    return {"stereo": {**tree, "classes": ["Car"], "settings": {"split": "val", "far_depth_m": 20.0},
                       "baselines": {"sgbm": base, "row_median": {}, "constant": {}}}}  # fmt: skip


def test_results_table_says_plainly_where_the_network_loses() -> None:
    losing = results_table(_metrics(net=3.0, sgbm=2.0))
    row = next(line for line in losing.splitlines() if line.startswith("| EPE, Car pixels beyond 20 m (px)"))
    assert row.split(" | ")[1:3] == ["3.00", "2.00"] and "**loses** to StereoSGBM (2.00)" in row
    winning = results_table(_metrics(net=1.0, sgbm=2.0))
    assert "loses" not in winning and "| EPE, all pixels (px) | 1.00 | 2.00 | -- | -- | beats StereoSGBM |" in winning


def test_results_table_names_its_metrics_and_survives_missing_files() -> None:
    table = results_table(load_metrics(ROOT / "data" / "metrics"))
    for needle in ("R40", "R11", "3D IoU 0.5", "AP3D@0.7", "(px)", "val split", "ground truth", "D1"):
        assert needle in table, needle
    assert results_table({}).startswith("| metric |") and "no metrics" in results_table({})
    only_stereo = results_table({"stereo": {"epe_subsets": {"all": 1.5}}})
    assert "| EPE, all pixels (px) | 1.50 | -- | -- | -- | -- |" in only_stereo and "AP3D" not in only_stereo


def test_every_study_opens_with_command_commit_machine_and_date() -> None:
    studies = _studies()
    assert len(studies) >= 10
    for path in studies:
        lines = path.read_text().splitlines()
        assert lines[0].startswith("# ") and lines[1] == "", f"{path.name}: a title, then a blank line"
        for pattern, line in zip(HEADER, lines[2:6], strict=True):
            assert pattern.match(line), f"{path.name}: header line {line!r} does not match {pattern.pattern}"


def test_the_experiments_index_lists_every_study_once() -> None:
    index = (EXPERIMENTS / "README.md").read_text()
    listed = [m for m in LINK.findall(index) if not m.startswith("..")]
    assert sorted(listed) == sorted(p.name for p in _studies())


@pytest.mark.parametrize("doc", ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").rglob("*.md"))])
def test_relative_links_resolve(doc: str) -> None:
    path = ROOT / doc
    for target in LINK.findall(path.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        file = target.split("#", 1)[0]
        assert (path.parent / file).exists(), f"{doc}: link {target} does not resolve"


def test_readme_links_to_the_docs() -> None:
    targets = {t.split("#", 1)[0] for t in LINK.findall(_readme())}
    for doc in ("docs/metrics.md", "docs/architecture.md", "docs/experiments/README.md"):
        assert doc in targets, f"README does not link {doc}"


@pytest.mark.integration  # runs the report stage's main
def test_report_stage_writes_results_md(tmp_path: Path) -> None:
    import json

    import yaml

    from stages import report as report_stage

    metrics = tmp_path / "metrics"
    metrics.mkdir()
    for name in ("stereo", "detection"):
        (metrics / f"{name}.json").write_text((ROOT / "data" / "metrics" / f"{name}.json").read_text())
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["paths"] = {k: str(tmp_path / k) for k in params["paths"]}  # nothing there but the metrics
    params["paths"]["metrics_dir"] = str(metrics)
    params["report"] = {**params["report"], "dir": str(tmp_path / "report"), "bev_frames": 0}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    assert report_stage.main(["--params", str(tmp_path / "params.yaml")]) == 0
    written = (tmp_path / "report" / "results.md").read_text()
    assert written == results_table({k: json.loads((metrics / f"{k}.json").read_text()) for k in ("stereo", "detection")})
    assert written == (ROOT / "data" / "report" / "results.md").read_text()
