"""MetricLogger: dvclive files only (no DVC repo, dvc.yaml or Studio), and resume without duplicate steps."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import pytest

from pipeline.train import MetricLogger


def _rows(tsv: Path) -> list[dict[str, str]]:
    with open(tsv, encoding="utf-8") as fobj:
        return list(csv.DictReader(fobj, delimiter="\t"))


def test_logs_steps_and_summary(tmp_path: Path) -> None:
    log = MetricLogger(tmp_path / "live")
    assert not (tmp_path / "live").exists()  # constructing touches nothing
    log.open()
    log.log(1, {"train/total": 2.0, "train/lr": 0.1})
    log.log(2, {"train/total": 1.5, "train/lr": 0.1})
    log.log(2, {"val/epe": 3.25, "epoch": 0})
    log.close()
    rows = _rows(tmp_path / "live" / "plots" / "metrics" / "train" / "total.tsv")
    assert [(r["step"], r["total"]) for r in rows] == [("1", "2.0"), ("2", "1.5")]
    summary = json.loads((tmp_path / "live" / "metrics.json").read_text())
    assert summary == {"train": {"total": 1.5, "lr": 0.1}, "val": {"epe": 3.25}, "epoch": 0, "step": 2}


def test_log_before_open_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="not open"):
        MetricLogger(tmp_path).log(1, {"a": 1.0})


def test_resume_cuts_rows_after_the_checkpoint_step(tmp_path: Path) -> None:
    log = MetricLogger(tmp_path)
    log.open()
    for step in range(1, 7):
        log.log(step, {"train/total": float(step)})
    log.close()  # the run "dies" after step 6; its last checkpoint was step 4
    log.open(resume_step=4)
    for step in (5, 6, 7):
        log.log(step, {"train/total": 10.0 * step})
    log.close()
    rows = _rows(tmp_path / "plots" / "metrics" / "train" / "total.tsv")
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5, 6, 7]
    assert [float(r["total"]) for r in rows][3:] == [4.0, 50.0, 60.0, 70.0]


def test_a_second_phase_continues_the_first_phases_curve(tmp_path: Path) -> None:
    """step_offset / epoch_offset: phase 2 logs after phase 1's 3 steps and 1 epoch, keeps its rows,
    and a resumed phase 2 (checkpoint at its own step 1) cuts only phase 2's later rows."""
    first = MetricLogger(tmp_path)
    first.open()
    for step in (1, 2, 3):
        first.log(step, {"train/total": float(step)})
    first.log(3, {"epoch": 0})
    first.close()
    second = MetricLogger(tmp_path, step_offset=3, epoch_offset=1)
    second.open()
    for step in (1, 2):
        second.log(step, {"train/total": 10.0 * step})
    second.log(2, {"epoch": 0})
    second.close()
    rows = _rows(tmp_path / "plots" / "metrics" / "train" / "total.tsv")
    assert [(int(r["step"]), float(r["total"])) for r in rows] == [(1, 1.0), (2, 2.0), (3, 3.0), (4, 10.0), (5, 20.0)]
    assert [(int(r["step"]), int(r["epoch"])) for r in _rows(tmp_path / "plots" / "metrics" / "epoch.tsv")] == [(3, 0), (5, 1)]
    second.open(resume_step=1)
    second.log(2, {"train/total": 99.0})
    second.close()
    rows = _rows(tmp_path / "plots" / "metrics" / "train" / "total.tsv")
    assert [(int(r["step"]), float(r["total"])) for r in rows] == [(1, 1.0), (2, 2.0), (3, 3.0), (4, 10.0), (5, 99.0)]
    with pytest.raises(ValueError, match="step_offset"):
        MetricLogger(tmp_path, step_offset=-1)


def test_fresh_open_clears_earlier_metrics(tmp_path: Path) -> None:
    log = MetricLogger(tmp_path)
    log.open()
    log.log(1, {"old/metric": 1.0})
    log.close()
    log.open()
    log.log(1, {"new/metric": 2.0})
    log.close()
    assert not (tmp_path / "plots" / "metrics" / "old").exists()
    assert json.loads((tmp_path / "metrics.json").read_text())["new"] == {"metric": 2.0}


@pytest.mark.integration
def test_no_dvc_side_effects_in_a_git_repository(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Plain dvclive would `dvc init` a Git repository without DVC and write a dvc.yaml.
    repo = tmp_path / "repo"
    repo.mkdir()
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    monkeypatch.chdir(repo)
    monkeypatch.setenv("DVC_STUDIO_TOKEN", "not-a-real-token")  # would make dvclive post to Studio
    monkeypatch.setenv("DVC_STUDIO_REPO_URL", "git@example.invalid:x/y.git")
    posts: list[str] = []
    monkeypatch.setattr("dvclive.studio.post_live_metrics", lambda event, *a, **k: posts.append(event))
    log = MetricLogger(repo / "live")
    log.open()
    log.log(1, {"train/total": 1.0})
    log.close()
    assert sorted(p.name for p in repo.iterdir()) == [".git", "live"]
    assert sorted(p.name for p in (repo / "live").iterdir()) == ["metrics.json", "plots"]
    assert posts == []
