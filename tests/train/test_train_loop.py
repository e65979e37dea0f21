"""fit in one process: schedule, learning, LR milestones, clipping, checkpoints, in-process resume, errors."""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn
from train_toy_job import ToyRegression, build_model, mse_loss, parse, toy_schedule, train, val_mse

from pipeline.train import CheckpointError, MetricLogger, StepInfo, TrainSchedule, fit, move_to, seed_everything
from pipeline.train.checkpoint import read_archive


def _args(tmp_path: Path, *extra: str) -> argparse.Namespace:
    return parse(["--ckpt-dir", str(tmp_path / "ck"), "--out", str(tmp_path / "model.pt"), *extra])


def _equal(a: nn.Module, b: nn.Module) -> bool:
    sb = b.state_dict()
    return all(torch.equal(v, sb[k]) for k, v in a.state_dict().items())


class _Interrupt(Exception):
    pass


def test_schedule_validation() -> None:
    with pytest.raises(ValueError, match="milestones must be strictly increasing"):
        TrainSchedule(epochs=3, batch_size=2, lr=1e-3, milestones=(2, 1))
    with pytest.raises(ValueError, match="lr and gamma must be > 0"):
        TrainSchedule(epochs=3, batch_size=2, lr=0.0)
    with pytest.raises(ValueError, match="grad_clip"):
        TrainSchedule(epochs=3, batch_size=2, lr=1e-3, grad_clip=0.0)
    paper = TrainSchedule(epochs=375, batch_size=32, lr=5e-4, milestones=(125, 187, 250), gamma=0.5)
    assert paper.trajectory_settings()["milestones"] == [125, 187, 250]


def test_fit_learns_and_follows_the_lr_milestones(tmp_path: Path) -> None:
    seed_everything(0)
    model = build_model("linear")
    schedule = TrainSchedule(epochs=6, batch_size=8, lr=0.05, milestones=(2, 4), gamma=0.5, seed=3)
    result = fit(model, ToyRegression(64), mse_loss, schedule, tmp_path, val_fn=val_mse)
    assert result.step == 6 * 8 and result.epochs_done == 6 and result.resumed_from_step is None
    assert [h["lr"] for h in result.history] == pytest.approx([0.05, 0.05, 0.025, 0.025, 0.0125, 0.0125])
    assert [h["step"] for h in result.history] == [8, 16, 24, 32, 40, 48]
    losses = [h["train_epoch/total"] for h in result.history]
    assert losses[-1] < 0.25 * losses[0]
    assert result.history[-1]["val/mse"] < 0.25 * result.history[0]["val/mse"]
    assert model.training  # val_fn ran in eval mode, training mode is back


def test_checkpoints_hold_the_position_inside_the_epoch(tmp_path: Path) -> None:
    seen: list[dict[str, int]] = []

    def on_step(info: StepInfo) -> None:
        if info.step in (3, 4, 5):
            progress = read_archive(tmp_path / "ck" / "last.pt")["progress"]
            seen.append({k: progress[k] for k in ("step", "epoch", "position")})

    args = _args(tmp_path, "--epochs", "2")  # 14 samples, batch 4: 4 steps per epoch; checkpoint every 3
    seed_everything(7)
    fit(build_model("mlp"), ToyRegression(14), mse_loss, toy_schedule(args), args.ckpt_dir, on_step=on_step)
    assert seen == [
        {"step": 3, "epoch": 0, "position": 3},  # mid-epoch
        {"step": 3, "epoch": 0, "position": 3},  # step 4 ends the epoch: saved after on_step
        {"step": 4, "epoch": 1, "position": 0},
    ]


def test_interrupted_and_resumed_in_process_equals_uninterrupted(tmp_path: Path) -> None:
    reference = train(_args(tmp_path / "ref", "--augment"))
    args = _args(tmp_path / "cut", "--augment")

    def stop(info: StepInfo) -> None:
        if info.step == 7:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        train(args, on_step=stop)
    resumed = train(args)
    assert resumed.resumed_from_step == 6
    assert resumed.step == reference.step == 12
    assert _equal(resumed.model, reference.model)
    assert resumed.history == reference.history


def test_a_resumed_run_writes_back_the_log_dvc_removed(tmp_path: Path) -> None:
    """DVC deletes a stage's outputs (the dvclive folder) before it runs the stage again: the resumed
    run restores the rows of its checkpoint, so its log equals an uninterrupted run's file for file."""
    reference = train(_args(tmp_path / "ref", "--live-dir", str(tmp_path / "ref" / "live")))
    live = tmp_path / "cut" / "live"
    args = _args(tmp_path / "cut", "--live-dir", str(live))

    def stop(info: StepInfo) -> None:
        if info.step == 7:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        train(args, on_step=stop)
    shutil.rmtree(live)  # what `dvc repro` does to the declared log folder
    resumed = train(args)
    assert resumed.resumed_from_step == 6 and reference.step == 12
    want, got = MetricLogger(tmp_path / "ref" / "live").snapshot(), MetricLogger(live).snapshot()
    assert "plots/metrics/train/total.tsv" in want
    assert got == want
    steps = [line.split("\t")[0] for line in got["plots/metrics/train/total.tsv"].splitlines()[1:]]
    assert steps == ["2", "4", "6", "8", "10", "12"]


def test_a_log_snapshot_cannot_write_outside_its_folder(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="outside"):
        MetricLogger(tmp_path / "live").restore({"../escape.tsv": "step\n"})
    assert not (tmp_path / "escape.tsv").exists()


class _GlobalNoise(ToyRegression):
    """A dataset that draws from NumPy's global generator (no keyed augment hook)."""

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        x, y = super().__getitem__(index)
        return x + float(np.random.normal(0.0, 0.1)), y


def test_global_rng_datasets_resume_exactly_in_the_main_process(tmp_path: Path) -> None:
    schedule = TrainSchedule(epochs=2, batch_size=4, lr=0.02, checkpoint_every=3, seed=5)

    def run(ckpt: Path, on_step: Callable[[StepInfo], None] | None = None) -> nn.Module:
        seed_everything(1)
        model = build_model("mlp")
        fit(model, _GlobalNoise(14), mse_loss, schedule, ckpt, on_step=on_step)
        return model

    def stop(info: StepInfo) -> None:
        if info.step == 5:
            raise _Interrupt

    reference = run(tmp_path / "ref")
    with pytest.raises(_Interrupt):
        run(tmp_path / "cut", stop)
    np.random.seed(12345)  # whatever the global state is now, the resumed run re-keys it
    assert _equal(run(tmp_path / "cut"), reference)


def test_rerun_of_a_finished_run_trains_nothing_and_more_epochs_continue(tmp_path: Path) -> None:
    first = train(_args(tmp_path))
    again = train(_args(tmp_path))
    assert again.resumed_from_step == first.step and again.step == first.step
    assert _equal(again.model, first.model)
    longer = train(_args(tmp_path, "--epochs", "4"))
    assert longer.step == first.step + 4 and len(longer.history) == 4


def test_checkpoint_of_other_settings_is_refused_or_restarted(tmp_path: Path) -> None:
    train(_args(tmp_path))
    with pytest.raises(
        CheckpointError,
        match=r"last\.pt: written by a run with other settings \(batch_size: checkpoint 4, now 7",
    ):
        train(_args(tmp_path, "--batch", "7"))
    seed_everything(7)
    with pytest.warns(UserWarning, match="starting afresh"):
        result = fit(
            build_model("mlp"),
            ToyRegression(14),
            mse_loss,
            TrainSchedule(epochs=1, batch_size=7, lr=0.02),
            tmp_path / "ck",
            restart_on_mismatch=True,
        )
    assert result.resumed_from_step is None and result.step == 2


def test_run_key_guards_what_the_schedule_does_not_know(tmp_path: Path) -> None:
    def go(key: dict[str, object], restart_on_mismatch: bool = False) -> int | None:
        seed_everything(1)
        schedule = TrainSchedule(epochs=1, batch_size=7, lr=0.02)
        result = fit(
            build_model("mlp"),
            ToyRegression(14),
            mse_loss,
            schedule,
            tmp_path,
            run_key=key,
            restart_on_mismatch=restart_on_mismatch,
        )
        return result.resumed_from_step

    assert go({"crop": [64, 128], "masks": "labels"}) is None
    assert go({"crop": (64, 128), "masks": "labels"}) == 2  # the same key (tuples read as lists): resumed
    with pytest.raises(CheckpointError, match="run_key: checkpoint .*'labels'.*now .*'learned'"):
        go({"crop": [64, 128], "masks": "learned"})
    with pytest.warns(UserWarning, match="starting afresh"):
        assert go({"crop": [64, 128], "masks": "learned"}, restart_on_mismatch=True) is None
    with pytest.raises(ValueError, match="JSON-compatible"):
        go({"bad": object()})


def test_checkpoint_of_another_model_is_refused(tmp_path: Path) -> None:
    train(_args(tmp_path))  # an MLP checkpoint
    with pytest.raises(CheckpointError, match=r"last\.pt: does not match Linear"):
        train(_args(tmp_path, "--model", "linear"))


def test_corrupt_checkpoint_is_refused(tmp_path: Path) -> None:
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "last.pt").write_bytes(b"\x00" * 100)
    with pytest.raises(CheckpointError, match=r"last\.pt: cannot be read"):
        train(_args(tmp_path))


def test_resume_false_starts_afresh(tmp_path: Path) -> None:
    train(_args(tmp_path))
    seed_everything(7)
    schedule = toy_schedule(_args(tmp_path))
    result = fit(build_model("mlp"), ToyRegression(14), mse_loss, schedule, tmp_path / "ck", resume=False)
    assert result.resumed_from_step is None and result.step == 12


def test_gradient_clipping_bounds_the_update(tmp_path: Path) -> None:
    model = nn.Linear(8, 1)
    with torch.no_grad():
        model.weight.fill_(100.0)  # a huge loss and gradient
    before = torch.cat([p.detach().flatten() for p in model.parameters()]).clone()
    schedule = TrainSchedule(epochs=1, batch_size=14, lr=1.0, grad_clip=0.5)
    def sgd(params, lr):
        return torch.optim.SGD(params, lr=lr)

    fit(model, ToyRegression(14), mse_loss, schedule, tmp_path, optimizer_factory=sgd)
    after = torch.cat([p.detach().flatten() for p in model.parameters()])
    assert torch.linalg.vector_norm(after - before) == pytest.approx(0.5, rel=1e-5)


def test_loss_fn_without_total_and_non_finite_losses_are_errors(tmp_path: Path) -> None:
    schedule = TrainSchedule(epochs=1, batch_size=7, lr=0.1)
    with pytest.raises(ValueError, match="'total'"):
        fit(nn.Linear(8, 1), ToyRegression(14), lambda m, b: {"mse": m(b[0]).mean()}, schedule, tmp_path)

    def nan_loss(model: nn.Module, batch: tuple[torch.Tensor, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {"total": model(batch[0]).mean() * float("nan")}

    with pytest.raises(FloatingPointError, match="non-finite loss at step 1"):
        fit(nn.Linear(8, 1), ToyRegression(14), nan_loss, schedule, tmp_path / "nan")


def test_move_to_keeps_containers() -> None:
    batch = {"a": torch.ones(2), "b": [torch.zeros(1), (torch.ones(1), "name")], "c": 3}
    moved = move_to(batch, torch.device("cpu"))
    assert moved["c"] == 3 and moved["b"][1][1] == "name" and isinstance(moved["b"][1], tuple)
    assert torch.equal(moved["a"], batch["a"])


def test_too_few_samples_for_a_batch_is_an_error(tmp_path: Path) -> None:
    schedule = TrainSchedule(epochs=1, batch_size=32, lr=0.1, drop_last=True)
    with pytest.raises(ValueError, match="14 samples make no batch of 32"):
        fit(nn.Linear(8, 1), ToyRegression(14), mse_loss, schedule, tmp_path)


def test_weight_average_is_returned_validated_and_resumed_exactly(tmp_path: Path) -> None:
    def run(path: Path, on_step: Callable[[StepInfo], None] | None = None) -> tuple[nn.Module, object]:
        seed_everything(0)
        model = build_model("linear")
        schedule = TrainSchedule(epochs=3, batch_size=8, lr=0.05, seed=1, ema_decay=0.9, checkpoint_every=5)
        result = fit(model, ToyRegression(32), mse_loss, schedule, path, val_fn=val_mse, on_step=on_step)
        return model, result

    last, ref = run(tmp_path / "ref")
    # the average trails the last weights: it is a different model, and the one fit returns
    assert ref.model is not last and not _equal(ref.model, last)
    # replaying the updates by hand gives the same average
    seed_everything(0)
    model = build_model("linear")
    avg = [p.detach().clone() for p in model.parameters()]
    schedule = TrainSchedule(epochs=3, batch_size=8, lr=0.05, seed=1)

    def track(_info: StepInfo) -> None:
        for a, p in zip(avg, model.parameters(), strict=True):
            a.mul_(0.9).add_(p.detach(), alpha=0.1)

    fit(model, ToyRegression(32), mse_loss, schedule, tmp_path / "manual", on_step=track)
    for a, p in zip(avg, ref.model.parameters(), strict=True):
        torch.testing.assert_close(a, p)

    def stop(info: StepInfo) -> None:
        if info.step == 7:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        run(tmp_path / "cut", on_step=stop)
    _, resumed = run(tmp_path / "cut")
    assert resumed.resumed_from_step == 5
    assert _equal(resumed.model, ref.model) and resumed.history == ref.history
