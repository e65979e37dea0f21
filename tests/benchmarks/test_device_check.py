"""The device check's CI form: ``benchmarks/device_check.py --device cpu --quick`` in a subprocess.

CPU against CPU, the parity figures must be exactly 0 (gradients within float noise), every row of the
table must be there, the DDP step's two gloo replicas must agree exactly, and the pipeline leg must say
that --quick skipped it.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import torch

from pipeline.train import select_device

# one xdist worker builds the report (a module fixture) once, and runs every test that reads it
pytestmark = pytest.mark.xdist_group("device_check")
ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "device_check.py"
ROWS = [
    "parity stereo float32", "parity segmenter float32", "parity detector float32",
    "parity stereo float64", "parity segmenter float64", "parity detector float64",
    "point sampling", "training step", "forward stereo", "forward segmenter", "forward detector",
    "forward total", "DDP step", "pipeline tiny",
]  # fmt: skip


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, Any]]:
    out = tmp_path_factory.mktemp("device_check") / "device_check.md"
    # this checkout's pipeline/ (not another editable install); one thread: the figures are not timed here
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, str(SCRIPT), "--device", "cpu", "--quick", "--threads", "1", "--out", str(out)]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    table = out.read_text()
    assert proc.stdout.strip().endswith(table.strip())  # the same table printed and written
    return table, json.loads(out.with_suffix(".json").read_text())


def _rows(table: str) -> dict[str, list[str]]:
    """Check name -> the row's cells (Setting, Figure, Tolerance / reference, Status)."""
    rows = {}
    for line in table.splitlines():
        if line.startswith("| ") and not line.startswith("| Check") and not line.startswith("|---"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            rows[cells[0]] = cells[1:]
    return rows


@pytest.mark.integration
def test_the_table_has_every_row_and_nothing_failed(report: tuple[str, dict[str, Any]]) -> None:
    table, raw = report
    rows = _rows(table)
    assert list(rows) == ROWS
    assert [r["check"] for r in raw["rows"]] == ROWS
    assert {name: cells[3] for name, cells in rows.items() if cells[3] not in ("pass", "info")} == {
        "pipeline tiny": "skipped"
    }
    assert "skipped: --quick" in rows["pipeline tiny"][1]
    assert raw["pipeline"] == {"skipped": "--quick"} and raw["quick"] is True and raw["device"] == "cpu"
    # the quick sizes are stated in the table
    assert "384 x 128" in rows["forward stereo"][0] and "1024 points" in rows["forward detector"][0]
    assert "paper 0.57 s/frame" in rows["forward total"][2]


@pytest.mark.integration
def test_cpu_against_cpu_parity_is_exact(report: tuple[str, dict[str, Any]]) -> None:
    _, raw = report
    parity = raw["parity"]
    for dtype in ("float32", "float64"):
        stereo, seg, det = parity["stereo"][dtype], parity["seg"][dtype], parity["detector"][dtype]
        assert stereo["disparity"] == stereo["confidence"] == stereo["logits"] == 0.0, (dtype, stereo)
        assert stereo["disparity_px_beyond_tol"] == 0 and stereo["pixels"] == 64 * 128
        assert seg["seg_logits"] == 0.0, (dtype, seg)
        assert det["rpn"] == det["boxes"] == det["scores"] == 0.0, (dtype, det)
        # the detector compares real output: proposals and boxes after NMS, the same number on both sides
        assert det["proposals_cpu"] == det["proposals_device"] > 0
        assert det["boxes_cpu"] == det["boxes_device"] > 0
    for name, step in raw["training_step"].items():
        assert step["loss"] == 0.0 and abs(step["grad"]) <= 1e-6, (name, step)  # backward: float noise at most
        assert step["loss_cpu"] > 0


@pytest.mark.integration
def test_the_ddp_step_keeps_the_replicas_equal_to_a_single_process_step(report: tuple[str, dict[str, Any]]) -> None:
    _, raw = report
    (attempt,) = raw["ddp"]["tries"]  # on CPU: gloo, no NCCL attempt
    assert attempt["backend"] == "gloo" and "error" not in attempt
    ranks = sorted(attempt["ranks"], key=lambda r: r["rank"])
    assert [r["rank"] for r in ranks] == [0, 1] and all(r["backend"] == "gloo" for r in ranks)
    assert all(r["spread"] == 0.0 for r in ranks)
    assert ranks[0]["reference"] <= 1e-6
    assert ranks[0]["mean_loss"] == pytest.approx(ranks[0]["reference_loss"], rel=1e-6)
    assert ranks[0]["loss"] != ranks[1]["loss"]  # each rank had its own sample
    assert ranks[0]["step_seconds"] > 0


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("device_check", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["device_check"] = module  # dataclasses look their module up
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules["device_check"]
    return module


def test_the_pipeline_leg_sets_every_device_key_of_the_profile() -> None:
    dc = _script()
    params = dc.compose_params(dc.TINY)
    keys = sorted(dc.device_keys(params["profile"], "profile"))
    assert keys == ["profile.detector.device", "profile.seg.device", "profile.stereo.device"]
    assert dc.pipeline_overrides(torch.device("cpu")) == [f"{k}=cpu" for k in dc.device_keys(params["profile"], "profile")]


def test_select_device_names_a_rank_beyond_the_gpus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert select_device("cuda", local_rank=0) == torch.device("cuda:0")
    assert select_device("cuda:0", local_rank=1) == torch.device("cuda:0")
    with pytest.raises(ValueError, match=r"'cuda:1' requested for LOCAL_RANK 1 but this machine has 1 CUDA device"):
        select_device("cuda", local_rank=1)
    with pytest.raises(ValueError, match=r"'cuda:2' requested but this machine has 1 CUDA device"):
        select_device("cuda:2")
