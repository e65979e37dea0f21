"""Report: paper-layout tables from hand-made metrics of several experiments and seeds (means and spreads
by hand), the paper's rows only in the paper's setting, figures rendered to PNG, absent metrics skipped."""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import yaml

from pipeline.report.experiments import Experiment, from_exp_show
from pipeline.report.tables import TABLES, build_table
from pipeline.report.write import write_report
from stages import report as report_stage
from stages.config import PathsConfig

ROWS = {  # ablation row -> (stereo.model.split, stereo.loss.alpha, detector.use_confidence)
    "hd3_baseline": (False, 0.0, False), "split_depth": (True, 0.0, False),
    "split_depth_pc": (True, 0.1, False), "none": (True, 0.1, True),
}  # fmt: skip


def detection(base: float) -> dict[str, Any]:
    """detection.json: AP = base + offsets that tell setting / metric / recall / difficulty apart."""
    off = {"strict": 0.0, "loose": 20.0}, {"bbox": 0.0, "bev": 5.0, "3d": 0.0, "aos": 0.0}, {"R11": 0.0, "R40": 1.0}
    diffs = {"easy": 2.0, "moderate": 0.0, "hard": -2.0}
    ap = {c: {s: {m: {r: {d: base + ci + off[0][s] + off[1][m] + off[2][r] + dv for d, dv in diffs.items()}
                      for r in off[2]} for m in off[1]} for s in off[0]}
          for ci, c in enumerate(("Car", "Pedestrian", "Cyclist"))}  # fmt: skip
    curves = {"Car": {"strict": {"3d": {"moderate": [1.0 - i / 40 for i in range(41)]}}}}
    return {"ap": ap, "n_valid_gt": {c: {"moderate": 150} for c in ap}, "curves": curves}


def stereo(absrel: float) -> dict[str, Any]:
    bins = [{"confidence_lo": i / 20, "confidence_hi": (i + 1) / 20, "pixels": 10 * i, "error_q1": 1.0,
             "error_median": 2.0 + i / 10, "error_q3": 4.0} for i in range(20)]  # fmt: skip
    bins[0].update(pixels=0, error_q1=None, error_median=None, error_q3=None)
    car = {"absrel": {"fg": absrel, "fg_far": 3 * absrel}, "silog": {"fg": 2 * absrel, "fg_far": 4 * absrel},
           "group": "car", "confidence": {"bins": bins}}
    return {**car, "groups": {"car": car}}


def params(row: str, seed: int, data: str = "synthetic", profile: str = "cpu_small") -> dict[str, Any]:
    split, alpha, conf = ROWS[row]
    return {"seed": seed, "data": {"name": data}, "profile": {"name": profile}, "masks": {"name": "learned"},
            "stereo": {"model": {"split": split}, "loss": {"alpha": alpha}}, "detector": {"use_confidence": conf}}


def _rev(name: str, p: dict[str, Any], metrics: dict[str, Any]) -> dict[str, Any]:
    """One entry shaped as DVC 3's `dvc exp show --json`."""
    return {"rev": f"{abs(hash(name)):040x}"[:40], "name": name, "error": None, "experiments": None,
            "data": {"params": {"params.yaml": {"data": p}},
                     "metrics": {path: {"data": d} for path, d in metrics.items()}}}  # fmt: skip


def exp_show(data: str = "synthetic", profile: str = "cpu_small") -> list[dict[str, Any]]:
    base = {"none": 60.0, "split_depth_pc": 58.0, "split_depth": 55.0, "hd3_baseline": 50.0}
    revs = []
    for row, ap in base.items():
        for seed in (0, 1):  # seed 1 is 2 AP points higher and 0.01 absRel lower
            metrics = {"data/metrics/detection.json": detection(ap + 2 * seed),
                       "data/metrics/stereo.json": stereo(0.05 + 0.01 * list(base).index(row) - 0.01 * seed)}
            revs.append(_rev(f"{row}-s{seed}", params(row, seed, data, profile), metrics))
    head = _rev("main", params("none", 0, data, profile),
                {"data/metrics/detection.json": detection(60.0), "data/metrics/stereo.json": stereo(0.05)})
    workspace = {**head, "rev": "workspace", "name": None}
    head["experiments"] = [{"revs": [r], "name": r["name"], "executor": None} for r in revs]
    return [workspace, head]


def test_exp_show_is_parsed_and_an_unchanged_workspace_left_out() -> None:
    exps = from_exp_show(exp_show())
    assert [e.name for e in exps][:3] == ["main", "none-s0", "none-s1"] and len(exps) == 9
    assert exps[2].seed == 1 and exps[2].metric_file("detection.json") is not None


def _table(key: str) -> Any:
    return next(t for t in TABLES if t.key == key)


def test_ablation_rows_pool_seeds_with_mean_and_spread() -> None:
    exps = [e for e in from_exp_show(exp_show()) if e.name != "main"]
    frame = build_table(_table("table_iv"), exps).frame
    # the paper's order, whatever the experiments' order
    assert list(frame.index) == ["HD3 baseline", "+ split depth", "+ L_pc", "+ confidence (CG-Stereo)"]
    row = frame.loc["+ L_pc"]
    # 58 and 60 (Car strict 3d R11 moderate = base + 0): mean 59, sample sd sqrt(2)
    assert row["AP3D@0.7 moderate"] == pytest.approx(59.0) and row["AP3D@0.7 moderate sd"] == pytest.approx(math.sqrt(2))
    assert row["APBEV@0.7 moderate"] == pytest.approx(64.0)  # bev: +5
    assert row["fg absRel"] == pytest.approx(0.055) and row["n seeds"] == 2
    assert row["fg>20m absRel"] == pytest.approx(0.165) and row["fg>20m SILog"] == pytest.approx(0.22)
    assert row["experiments"] == "split_depth_pc-s0 split_depth_pc-s1" and row["seeds"] == "0 1"
    assert "detector.use_confidence=False" in row["params"] and "seed" not in row["params"]
    assert (frame["source"] == "ours").all()  # synthetic data: no paper rows
    md = build_table(_table("table_iv"), exps).markdown
    assert "| + L_pc | 0.165 ± 0.021 | 0.220 ± 0.028 | 0.055 ± 0.007 | 0.110 ± 0.014 | 59.00 ± 1.41 | 64.00 ± 1.41 | 0 1 |" in md
    assert "left out: the setting is not the paper's" in md


def test_table_ii_reads_strict_for_07_and_loose_for_05_at_r11() -> None:
    exps = [Experiment("a", "r", params("none", 0), {"m/detection.json": detection(40.0)})]
    row = build_table(_table("table_ii"), exps).frame.iloc[0]
    assert row["AP3D@0.7 easy"] == 42.0 and row["AP3D@0.5 easy"] == 62.0 and row["APBEV@0.5 hard"] == 63.0
    assert row["Car GT moderate"] == 150
    iii = build_table(_table("table_iii"), exps).frame
    assert iii.iloc[0]["Cyclist AP3D moderate"] == 40.0 + 2 + 1  # class offset 2, R40 +1
    assert list(iii.index) == ["our stereo network, estimated masks (learned)"]  # the clouds and the masks
    assert iii.iloc[0]["Pedestrian AP3D@0.25 moderate"] == 40.0 + 1 + 20 + 1  # loose: IoU 0.25 (+20)


def test_oracle_masks_are_table_v_rows_and_table_v_holds_the_full_method_only() -> None:
    exps = [e for e in from_exp_show(exp_show()) if e.name != "main"]
    oracle = params("none", 0)
    oracle["masks"] = {"name": "labels"}
    metrics = {"m/detection.json": detection(70.0), "m/stereo.json": stereo(0.03)}
    exps.append(Experiment("labelled_masks-s0", "r", oracle, metrics))
    iv = build_table(_table("table_iv"), exps)
    assert "labelled_masks-s0" not in " ".join(iv.frame["experiments"]) and len(iv.frame) == 4
    assert list(iv.frame.index)[-1] == "+ confidence (CG-Stereo)"  # no params appended: no other row shares it
    ii = build_table(_table("table_ii"), exps).frame  # Table II names the oracle masks in the row
    assert list(ii.index) == [*iv.frame.index, "+ confidence (CG-Stereo), labelled masks (oracle)"]
    assert "labelled (oracle) masks left out" in iv.markdown
    v = build_table(_table("table_v"), exps)
    assert list(v.frame.index) == ["estimated masks (learned)", "labelled masks (oracle)"]
    assert v.frame.loc["labelled masks (oracle)", "AP3D@0.7 moderate"] == 70.0
    assert v.frame.loc["estimated masks (learned)", "AP3D@0.7 moderate"] == pytest.approx(61.0)  # 60, 62
    assert "only the full method's rows" in v.markdown
    # a lone run of another row is still a Table V row: the selection never empties a table
    lone = [e for e in exps if e.name == "hd3_baseline-s0"]
    assert build_table(_table("table_v"), lone).frame.iloc[0]["experiments"] == "hd3_baseline-s0"
    assert build_table(_table("table_iv"), [exps[-1]]).frame.iloc[0]["experiments"] == "labelled_masks-s0"


def test_the_gap_table_has_a_row_per_cloud_source_and_the_ablation_tables_none() -> None:
    exps = [e for e in from_exp_show(exp_show()) if e.name != "main"]
    for source, base in (("sgbm", 10.0), ("lidar", 80.0), ("depth", 70.0)):
        p = params("none", 0)
        p["clouds"] = {"source": source}
        exps.append(Experiment(f"{source}-s0", "r", p, {"m/detection.json": detection(base), "m/stereo.json": stereo(0.05)}))
    refined = params("none", 0)  # a refinement option's run: a row of its own, never the method's
    refined["clouds"] = {"source": "stereo", "min_confidence": 0.7, "instance_fit": "none"}
    exps.append(Experiment("conf-s0", "r", refined, {"m/detection.json": detection(20.0), "m/stereo.json": stereo(0.05)}))
    fg_first = params("none", 0)  # the input sampling's option: a row of its own too
    fg_first["detector"] = {**fg_first.get("detector", {}), "foreground_share": 0.5}
    exps.append(Experiment("fg-s0", "r", fg_first, {"m/detection.json": detection(21.0), "m/stereo.json": stereo(0.05)}))
    gap = build_table(_table("table_gap"), exps)
    # the paper-style order (upper bounds first), the full method's rows only, one per source
    assert list(gap.frame.index) == ["LiDAR (upper bound)", "completed GT depth (a perfect stereo network)",
                                     "our stereo network", "our stereo network + foreground points of confidence >= 0.7",
                                     "our stereo network + up to 0.5 of the input points from the foreground",
                                     "OpenCV SGBM (no training)"]  # fmt: skip
    assert gap.frame.loc["our stereo network + foreground points of confidence >= 0.7", "experiments"] == "conf-s0"
    assert gap.frame.loc["LiDAR (upper bound)", "AP3D@0.5 moderate R40"] == 80.0 + 20 + 1  # loose +20, R40 +1
    assert gap.frame.loc["completed GT depth (a perfect stereo network)", "APBEV@0.7 moderate R40"] == 70.0 + 5 + 1
    assert gap.frame.loc["our stereo network", "AP3D@0.7 moderate R40"] == pytest.approx(62.0)  # none-s0/s1: 61, 63
    assert gap.frame.loc["our stereo network", "experiments"] == "none-s0 none-s1"
    assert gap.frame.loc["OpenCV SGBM (no training)", "AP3D@0.5 moderate R11"] == 30.0
    for key in ("table_iv", "table_v"):  # the ablation tables compare stereo networks: other clouds stay out
        t = build_table(_table(key), exps)
        names = set(t.frame["experiments"].str.cat(sep=" ").split())
        assert not names & {"lidar-s0", "depth-s0", "sgbm-s0", "conf-s0"} and "none-s0" in names
    assert "clouds.source" in build_table(_table("table_iv"), exps).markdown
    ii = build_table(_table("table_ii"), exps).frame  # Table II names the clouds in the row
    assert "+ confidence (CG-Stereo), clouds: LiDAR (upper bound)" in ii.index


def test_table_iv_depth_is_the_car_groups_whatever_the_first_group() -> None:
    car = stereo(0.05)
    ped = {"absrel": {"fg": 0.3}, "silog": {"fg": 0.6}, "group": "ped_cyc"}
    both = {**car, "groups": {"car": car["groups"]["car"], "ped_cyc": ped}}
    ped_first = {**ped, "groups": {"ped_cyc": ped, "car": car["groups"]["car"]}}
    only_ped = {**ped, "groups": {"ped_cyc": ped}}
    spec = _table("table_iv")
    for metrics, expected in ((both, 0.05), (ped_first, 0.05), (only_ped, None), ({**ped}, None)):
        exp = Experiment("a", "r", params("none", 0), {"stereo.json": metrics})
        assert spec.extract(exp)["fg absRel"] == expected


def test_paper_rows_only_in_the_papers_setting() -> None:
    exps = from_exp_show(exp_show("kitti", "paper"))
    frame = build_table(_table("table_iv"), exps).frame
    paper = frame[frame["source"] == "paper"]
    assert paper.loc["HD3 baseline (paper)", "AP3D@0.7 moderate"] == 52.48
    assert math.isnan(paper.loc["+ confidence (paper)", "fg absRel"])
    # the paper's depth columns are foreground beyond 20 m; its all-foreground measure is not published
    assert paper.loc["+ L_pc (paper)", "fg>20m absRel"] == 0.027 and math.isnan(paper.loc["+ L_pc (paper)", "fg absRel"])
    t2 = build_table(_table("table_ii"), exps).frame
    assert t2.loc["CG-Stereo (paper)", "APBEV@0.7 moderate"] == 68.69


def test_write_report_tables_figures_and_skips(tmp_path: Path) -> None:
    exps = from_exp_show(exp_show())
    summary = write_report(exps, tmp_path / "report")
    assert summary["tables"] == ["table_ii", "table_iii", "table_iv", "table_v", "table_gap"]
    assert summary["figures"] == ["fig5_confidence_car.png", "pr_Car.png"]
    for name in summary["figures"]:
        assert (tmp_path / "report" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    t5 = pd.read_csv(tmp_path / "report" / "table_v.csv", index_col="row")
    # Table V holds the full method's runs only (main, none-s0, none-s1): one row, its three runs
    assert list(t5.index) == ["estimated masks (learned)"] and t5.iloc[0]["experiments"] == "main none-s0 none-s1"
    text = (tmp_path / "report" / "report.md").read_text()
    assert "![pr_Car.png](pr_Car.png)" in text and "### Table II" in text
    listed = pd.read_csv(tmp_path / "report" / "experiments.csv")
    assert "stereo.model.split" in listed.columns and "seed" in listed.columns
    # nothing but depth metrics: the detection tables and PR curves are skipped, saying why
    bare = [Experiment("w", "workspace", params("none", 0), {"stereo.json": {"absrel": {"fg": 0.1}}})]
    summary = write_report(bare, tmp_path / "bare")
    assert summary["tables"] == ["table_iv"] and summary["figures"] == []
    assert set(summary["skipped"]) == {"table_ii", "table_iii", "table_v", "table_gap", "fig5", "pr_curves"}
    assert "Skipped: no experiment has the metrics of table_ii" in (tmp_path / "bare" / "report.md").read_text()


@pytest.mark.integration
def test_report_stage_on_this_run_and_on_saved_experiments(tmp_path: Path) -> None:
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    (metrics / "stereo.json").write_text(json.dumps(stereo(0.04)))
    (metrics / "detection.json").write_text(json.dumps(detection(30.0)))
    p = params("none", 0)
    p["paths"] = {f.name: str(tmp_path / f.name) for f in fields(PathsConfig)}
    p["paths"]["metrics_dir"] = str(metrics)
    p["report"] = {"dir": str(tmp_path / "report")}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(p))
    assert report_stage.main(["--params", str(tmp_path / "params.yaml")]) == 0
    t4 = pd.read_csv(tmp_path / "report" / "table_iv.csv", index_col="row")
    assert t4.loc["+ confidence (CG-Stereo)", "AP3D@0.7 moderate"] == 30.0
    (tmp_path / "shown.json").write_text(json.dumps(exp_show()))
    report_stage.main(["--params", str(tmp_path / "params.yaml"), "--exp-show", str(tmp_path / "shown.json")])
    # the input travels with the report, even when it was read from the report folder itself
    assert json.loads((tmp_path / "report" / "experiments.json").read_text()) == exp_show()
    (tmp_path / "report" / "experiments.json").rename(tmp_path / "report" / "kept.json")
    report_stage.main(["--params", str(tmp_path / "params.yaml"), "--exp-show", str(tmp_path / "report" / "kept.json")])
    assert json.loads((tmp_path / "report" / "experiments.json").read_text()) == exp_show()
    t4 = pd.read_csv(tmp_path / "report" / "table_iv.csv", index_col="row")
    assert len(t4) == 4  # the main commit has the params of none-s0: one more run of that row
    assert t4.loc["+ confidence (CG-Stereo)", "experiments"] == "main none-s0 none-s1"


def test_select_entries_keeps_the_named_experiments_and_their_commits() -> None:
    from pipeline.report.experiments import select_entries

    shown = exp_show()
    cut = select_entries(shown, ["main", "none-s1", "hd3_baseline-s0"])
    assert [e.name for e in from_exp_show(cut)] == ["main", "none-s1", "hd3_baseline-s0"]  # the order shown
    only_exp = from_exp_show(select_entries(shown, ["split_depth-s1"]))  # its commit row stays, without data
    assert [e.name for e in only_exp] == ["split_depth-s1"]
    with pytest.raises(ValueError, match="no experiment or commit named nope"):
        select_entries(shown, ["none-s0", "nope"])


def test_a_knob_an_older_run_lacks_is_no_difference_between_rows() -> None:
    old = params("none", 0)  # ran before detector.sampling existed
    new, other = params("none", 0), params("none", 0)
    new["detector"]["sampling"], other["detector"]["sampling"] = "pointrcnn", "half_far"
    old["clouds"], new["clouds"], other["clouds"] = {"source": "sgbm"}, {"source": "stereo"}, {"source": "stereo"}
    exps = [Experiment(n, "r", p, {"m/detection.json": detection(b)})
            for n, p, b in (("old", old, 20.0), ("new", new, 10.0), ("other", other, 9.0))]  # fmt: skip
    frame = build_table(_table("table_gap"), exps).frame
    assert frame.loc["OpenCV SGBM (no training)", "params"] == "clouds.source=sgbm, detector.sampling=None"
    assert "our stereo network (clouds.source=stereo, detector.sampling=half_far)" in frame.index


def test_table_iii_holds_a_row_per_cloud_source_in_the_bounds_order() -> None:
    exps = []
    for source, base in (("sgbm", 10.0), ("stereo", 20.0), ("lidar", 60.0), ("depth", 50.0)):
        p = params("none", 0)
        p["profile"]["stereo_groups"] = ["ped_cyc"]
        p["clouds"] = {"source": source, "depth_noise": "none"}
        exps.append(Experiment(f"pc-{source}", "r", p, {"m/detection.json": detection(base)}))
    noisy = params("none", 0)
    noisy["clouds"] = {"source": "depth", "depth_noise": "object", "depth_noise_px": 1.0}
    exps.append(Experiment("pc-noisy", "r", noisy, {"m/detection.json": detection(5.0)}))
    iii = build_table(_table("table_iii"), exps)
    assert list(iii.frame.index) == [f"{row}, estimated masks (learned)" for row in (
        "LiDAR (upper bound)", "completed GT depth (a perfect stereo network)", "our stereo network",
        "OpenCV SGBM (no training)")]  # fmt: skip
    assert iii.frame.loc["LiDAR (upper bound), estimated masks (learned)", "Pedestrian AP3D moderate"] == 60.0 + 1 + 1
    assert "pc-noisy" not in iii.frame["experiments"].str.cat(sep=" ") and "noise left out" in iii.markdown
    seg = {"iou": {"Pedestrian": 0.09, "Cyclist": 0.23}}
    learned = Experiment("pc-l", "r", params("none", 0), {"m/detection.json": detection(1.0), "m/segmentation.json": seg})
    oracle = params("none", 0)
    oracle["masks"] = {"name": "labels"}
    masked = build_table(_table("table_iii"), [learned, Experiment("pc-o", "r", oracle, {"m/detection.json": detection(2.0)})])
    assert masked.frame.loc["our stereo network, estimated masks (learned)", "Pedestrian mask IoU"] == 0.09
    assert masked.frame.loc["our stereo network, labelled masks (oracle)", "Cyclist mask IoU"] == 1.0
    # each row's depth error: the network's or SGBM's foreground EPE, none for LiDAR and GT depth
    fg = {"epe_subsets": {"fg": 13.2}, "baselines": {"sgbm": {"epe_subsets": {"fg": 3.1}}}}
    with_epe = [Experiment(e.name, e.rev, e.params, {**e.metrics, "m/stereo.json": fg}) for e in exps[:4]]
    epe = build_table(_table("table_iii"), with_epe).frame["clouds fg EPE px"]
    assert epe.dropna().to_dict() == {
        "our stereo network, estimated masks (learned)": 13.2, "OpenCV SGBM (no training), estimated masks (learned)": 3.1,
    }  # fmt: skip
    cars_only = Experiment("c", "r", params("none", 0), {"m/segmentation.json": seg})  # a mask IoU, no ped AP
    assert build_table(_table("table_iii"), [cars_only]).skipped
