"""train_seg SIGKILLed one step after a mid-epoch checkpoint and started again ends with bitwise the weights
(and the epoch history) of an unbroken run. Real stage, subprocesses, tiny profile on a synthetic world.

4 train frames, batch 2 (2 steps per epoch), 2 epochs, a checkpoint every step: the killed run saves the
mid-epoch checkpoint of step 1, trains step 2 and validates, and dies just before the end-of-epoch
checkpoint; the rerun resumes at step 1 and redoes step 2. The reference runs the same params unbroken.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml

from pipeline.masks.segnet import load_seg_model
from pipeline.train.checkpoint import read_archive
from stages import depth_gt, ingest, mask_gt, synthesize
from stages.compose_params import compose

# the integration tier (tests/tiers.py)
pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
TINY = ["profile=tiny", "data.synth.n_train=4", "data.synth.n_val=1", "data.synth.n_test=0", "data.splits=[train,val]",
        "data.synth.scale=0.25", "profile.seg.epochs=2", "profile.seg.checkpoint_every=1"]  # fmt: skip

# SIGKILL the process at the 2nd checkpoint write (before it), i.e. after step 2 and its validation
KILL_AT_SECOND_SAVE = """
import os, signal
import pipeline.train.loop as loop
original, calls = loop._save, [0]
def save(run):
    calls[0] += 1
    if calls[0] == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    original(run)
loop._save = save
"""
# print the step the run resumed from (None: a fresh start)
REPORT_RESUME = """
import pipeline.train.loop as loop
original = loop._restore
def restore(run, restart_on_mismatch):
    step = original(run, restart_on_mismatch)
    print("RESUMED-FROM", step, flush=True)
    return step
loop._restore = restore
"""


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """params of a tiny synthetic world with frames and GT masks (what train_seg reads)."""
    root = tmp_path_factory.mktemp("segworld")
    params: dict[str, Any] = yaml.safe_load(compose(TINY, conf_dir=ROOT / "conf"))
    params["paths"].update(synthetic_root=str(root / "raw"), frames=str(root / "frames.zarr"),
                           depth_gt=str(root / "depth_gt.zarr"), masks_gt=str(root / "masks_gt.zarr"),
                           metrics_dir=str(root / "metrics"))  # fmt: skip
    params["data"]["root"] = str(root / "raw")
    file = root / "params.yaml"
    file.write_text(yaml.safe_dump(params))
    for stage in (synthesize, ingest, depth_gt, mask_gt):
        stage.main(["--params", str(file)])
    return params


def _train(params: dict[str, Any], run: Path, patch: str = "") -> tuple[int, str]:
    """Run train_seg in a subprocess (one thread) with ``patch`` applied first; (return code, output)."""
    params = {**params, "paths": {**params["paths"], "seg_model": str(run / "seg.pt"),
                                  "checkpoints_dir": str(run / "ckpt"), "logs_dir": str(run / "logs")}}  # fmt: skip
    file = run / "params.yaml"
    run.mkdir(exist_ok=True)
    file.write_text(yaml.safe_dump(params))
    script = textwrap.dedent(patch) + f"\nimport stages.train_seg\nstages.train_seg.main(['--params', {str(file)!r}])\n"
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=600)
    return proc.returncode, proc.stdout + proc.stderr


def test_killed_and_resumed_train_seg_equals_uninterrupted_run(world: dict[str, Any], tmp_path: Path) -> None:
    rc, out = _train(world, tmp_path / "clean")
    assert rc == 0, out[-3000:]

    cut = tmp_path / "cut"
    rc, out = _train(world, cut, KILL_AT_SECOND_SAVE)
    assert rc == -signal.SIGKILL, out[-3000:]
    assert not (cut / "seg.pt").exists()
    progress = read_archive(cut / "ckpt" / "seg" / "last.pt")["progress"]
    assert (progress["step"], progress["epoch"], progress["position"]) == (1, 0, 1)  # mid-epoch

    rc, out = _train(world, cut, REPORT_RESUME)
    assert rc == 0, out[-3000:]
    assert "RESUMED-FROM 1" in out.splitlines(), out[-3000:]  # resumed, not restarted
    assert not (cut / "ckpt" / "seg").exists()

    clean_model, clean_meta = load_seg_model(tmp_path / "clean" / "seg.pt")
    cut_model, cut_meta = load_seg_model(cut / "seg.pt")
    assert clean_meta["steps"] == cut_meta["steps"] == 4
    assert cut_meta["history"] == clean_meta["history"]
    a, b = clean_model.state_dict(), cut_model.state_dict()
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), f"{name} differs after resume"
