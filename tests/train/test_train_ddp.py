"""DDP: two gloo CPU processes under torchrun train the toy linear model like one process with the full batch.

With a linear model, a mean loss and no batch norm, averaging the gradients of two ranks that each
see half of every global batch equals the gradient of one process on the whole batch, so the
weights agree to float rounding. The job re-runs itself under torchrun via run_maybe_distributed.
"""

from __future__ import annotations

import csv
import socket
from pathlib import Path

import pytest
import torch
from train_toy_job import build_model, parse, run_job, train

from pipeline.train import inside_torchrun, load_model, run_maybe_distributed, select_device, torchrun_command
from pipeline.train.checkpoint import read_archive


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.integration
def test_two_gloo_processes_match_one_process_with_the_full_batch(tmp_path: Path) -> None:
    common = ["--model", "linear", "--samples", "16", "--batch", "4", "--epochs", "3", "--ckpt-every", "5"]
    ddp = tmp_path / "ddp"
    args = [
        "--ckpt-dir",
        str(ddp / "ck"),
        "--out",
        str(ddp / "m.pt"),
        "--live-dir",
        str(ddp / "live"),
        *common,
    ]
    log = tmp_path / "ddp.log"
    rc = run_job([*args, "--nproc", "2", "--port", str(_free_port())], log)
    assert rc == 0, log.read_text()

    single = train(parse(["--ckpt-dir", str(tmp_path / "one"), "--out", str(tmp_path / "one.pt"), *common]))
    model = build_model("linear")
    assert load_model(ddp / "m.pt", model)["step"] == 12
    for (name, a), b in zip(model.state_dict().items(), single.model.state_dict().values(), strict=True):
        torch.testing.assert_close(
            a, b, rtol=1e-5, atol=1e-6, msg=f"{name} differs between DDP and one process"
        )
    assert not torch.equal(model.weight, build_model("linear").weight)  # it did train

    checkpoint = read_archive(ddp / "ck" / "last.pt")
    assert checkpoint["world_size"] == 2 and checkpoint["progress"]["step"] == 12
    assert not any(k.startswith("module.") for k in checkpoint["model"])  # the bare model, not the wrapper
    with open(ddp / "live" / "plots" / "metrics" / "train" / "total.tsv", encoding="utf-8") as fobj:
        steps = [int(r["step"]) for r in csv.DictReader(fobj, delimiter="\t")]
    assert steps == [2, 4, 6, 8, 10, 12]  # rank 0 alone logged
    with open(ddp / "live" / "plots" / "metrics" / "val" / "mse.tsv", encoding="utf-8") as fobj:
        val_rows = list(csv.DictReader(fobj, delimiter="\t"))
    assert [int(r["step"]) for r in val_rows] == [4, 8, 12]
    assert float(val_rows[-1]["mse"]) == pytest.approx(single.history[-1]["val/mse"], rel=1e-5)


def test_torchrun_command_separates_the_program_arguments() -> None:
    cmd = torchrun_command(3, ["-m", "stages.train_stereo"], ["--log", "x"], master_port=1234)
    assert cmd[1:5] == ["-m", "torch.distributed.run", "--nproc_per_node", "3"]
    assert cmd[-5:] == ["-m", "stages.train_stereo", "--", "--log", "x"]
    assert "--master_port" in cmd and "--standalone" not in cmd
    assert "--standalone" in torchrun_command(2, ["job.py"], [])


def test_one_process_runs_in_place(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    assert run_maybe_distributed(1, lambda: calls.append(1)) == 0
    monkeypatch.setenv("LOCAL_RANK", "0")
    monkeypatch.setenv("WORLD_SIZE", "2")
    assert inside_torchrun()
    assert run_maybe_distributed(2, lambda: calls.append(2)) == 0  # already a torchrun worker
    assert calls == [1, 2]
    with pytest.raises(ValueError, match="nproc"):
        run_maybe_distributed(0, lambda: None)


def test_select_device() -> None:
    assert select_device() == torch.device("cpu")
    assert select_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            select_device("cuda")
    with pytest.raises(ValueError, match="unknown device"):
        select_device("tpu")
