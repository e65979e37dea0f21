"""What a training run prints into a log (stdout and stderr a file, not a terminal): one line per
epoch from rank 0 only, no carriage returns, no warnings.

The job is the toy regression of ``train_toy_job.py``, trained by two gloo CPU processes under
torchrun (as a stage with ``nproc: 2`` is), its output appended to a file as a ``dvc repro`` log is.
"""

from __future__ import annotations

import os
import re
import socket
from pathlib import Path

import pytest
from train_toy_job import parse, run_job, train

ROOT = Path(__file__).resolve().parents[2]
EPOCH_LINE = re.compile(r"^train epoch (\d+)/3  step (\d+)/12  loss \S+  val mse \S+  elapsed .+  left ~.+$")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.integration  # a two-process torchrun
def test_a_two_process_run_prints_each_epoch_line_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the job is a script: without this its `pipeline` would be the installed one, not this checkout's
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    log = tmp_path / "run.log"
    args = ["--ckpt-dir", str(tmp_path / "ck"), "--out", str(tmp_path / "m.pt"), "--model", "linear",
            "--samples", "16", "--batch", "4", "--epochs", "3", "--nproc", "2", "--port", str(_free_port())]  # fmt: skip
    assert run_job(args, log) == 0, log.read_text()
    text = log.read_text()
    assert "\r" not in text
    lines = text.splitlines()
    epochs = [EPOCH_LINE.match(line) for line in lines]
    assert [(m.group(1), m.group(2)) for m in epochs if m] == [("1", "4"), ("2", "8"), ("3", "12")]
    assert len(lines) == 3, text  # nothing else: no line of rank 1, no progress bar, no warning
    assert not re.search(r"warn", text, re.IGNORECASE)


def test_a_resumed_run_prints_the_epochs_it_trains(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = parse(["--ckpt-dir", str(tmp_path / "ck"), "--out", str(tmp_path / "m.pt"), "--epochs", "2"])
    train(args)
    first = capsys.readouterr()
    assert first.out == "" and "\r" not in first.err
    assert [line.split("  ")[0] for line in first.err.splitlines()] == ["train epoch 1/2", "train epoch 2/2"]
    train(parse(["--ckpt-dir", str(tmp_path / "ck"), "--out", str(tmp_path / "m.pt"), "--epochs", "3"]))
    assert [line.split("  ")[:2] for line in capsys.readouterr().err.splitlines()] == [["train epoch 3/3", "step 12/12"]]
