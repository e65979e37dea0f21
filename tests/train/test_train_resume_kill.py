"""A training process SIGKILLed mid-epoch and started again ends with bitwise the weights of an unbroken run.

The toy job (``train_toy_job.py``) runs in a subprocess: 14 samples, batch 4 (4 steps per epoch),
3 epochs, a checkpoint every 3 steps, LR milestones, dropout, keyed augmentation, shuffling. It kills
itself with SIGKILL right after step 10, one step after the mid-epoch checkpoint of step 9; the
rerun resumes there. The reference is the same job run in this process without interruption.
"""

from __future__ import annotations

import csv
import signal
from pathlib import Path

import pytest
import torch
from train_toy_job import build_model, parse, run_job, train

from pipeline.train import load_model
from pipeline.train.checkpoint import read_archive

# the integration tier (tests/tiers.py)
pytestmark = pytest.mark.integration


def _steps(tsv: Path) -> list[int]:
    with open(tsv, encoding="utf-8") as fobj:
        return [int(r["step"]) for r in csv.DictReader(fobj, delimiter="\t")]


@pytest.mark.parametrize("workers", [0, 2])
def test_killed_and_resumed_run_equals_uninterrupted_run(tmp_path: Path, workers: int) -> None:
    common = ["--augment", "--epochs", "3", "--ckpt-every", "3"]
    ref_dir, cut_dir = tmp_path / "ref", tmp_path / "cut"
    reference = train(parse(["--ckpt-dir", str(ref_dir / "ck"), "--out", str(ref_dir / "m.pt"), *common]))

    args = [
        *(
            "--ckpt-dir",
            str(cut_dir / "ck"),
            "--out",
            str(cut_dir / "m.pt"),
            "--live-dir",
            str(cut_dir / "live"),
        ),
        *common,
        *("--workers", str(workers)),
    ]
    log = tmp_path / "job.log"
    rc = run_job([*args, "--kill-at-step", "10"], log)
    assert rc == -signal.SIGKILL, log.read_text()
    assert not (cut_dir / "m.pt").exists()
    progress = read_archive(cut_dir / "ck" / "last.pt")["progress"]
    assert (progress["step"], progress["epoch"], progress["position"]) == (9, 2, 1)  # mid-epoch

    assert run_job(args, log) == 0, log.read_text()
    resumed = build_model("mlp")
    meta = load_model(cut_dir / "m.pt", resumed)
    assert meta == {"model": "mlp", "step": 12}
    for (name, a), b in zip(resumed.state_dict().items(), reference.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), f"{name} differs after resume"

    # the log continues the step axis: rows of the killed run after step 9 were replaced, not doubled
    metrics = cut_dir / "live" / "plots" / "metrics"
    assert _steps(metrics / "train" / "total.tsv") == [2, 4, 6, 8, 10, 12]
    assert _steps(metrics / "val" / "mse.tsv") == [4, 8, 12]
