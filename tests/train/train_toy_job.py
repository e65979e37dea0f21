"""A toy training job for the tests of ``pipeline.train``: a small regression net on a fixed dataset.

Run as a script it trains with :func:`pipeline.train.fit` and writes the final model file, e.g.::

    python tests/train/train_toy_job.py --ckpt-dir /tmp/ck --out /tmp/model.pt --live-dir /tmp/live
    python tests/train/train_toy_job.py ... --kill-at-step 10     # SIGKILLs itself after step 10
    python tests/train/train_toy_job.py ... --nproc 2 --port 29500 # re-runs itself under torchrun

The tests also import it to run the same job in-process as the uninterrupted reference.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset

from pipeline.train import (
    FitResult,
    MetricLogger,
    StepInfo,
    TrainSchedule,
    fit,
    is_main_process,
    run_maybe_distributed,
    save_model,
    seed_everything,
)

FEATURES = 8


class ToyRegression(Dataset[tuple[torch.Tensor, torch.Tensor]]):
    """``n`` fixed samples (x (8,) float32, y (1,) float32) with y = x . w + noise."""

    def __init__(self, n: int, seed: int = 1234) -> None:
        gen = torch.Generator().manual_seed(seed)
        self.x = torch.randn(n, FEATURES, generator=gen)
        w = torch.linspace(-1.0, 1.0, FEATURES)
        self.y = (self.x @ w + 0.1 * torch.randn(n, generator=gen)).unsqueeze(1)

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        return self.x[index], self.y[index]


def jitter(sample: tuple[torch.Tensor, torch.Tensor], rng: np.random.Generator) -> Any:
    """A random augmentation: Gaussian noise on the inputs, drawn from the keyed generator."""
    x, y = sample
    return x + torch.from_numpy(rng.normal(0.0, 0.05, FEATURES).astype(np.float32)), y


def build_model(kind: str) -> nn.Module:
    """ "linear": one Linear layer (DDP-equivalent); "mlp": Linear-ReLU-Dropout-Linear."""
    if kind == "linear":
        return nn.Linear(FEATURES, 1)
    return nn.Sequential(nn.Linear(FEATURES, 16), nn.ReLU(), nn.Dropout(0.2), nn.Linear(16, 1))


def mse_loss(model: nn.Module, batch: tuple[torch.Tensor, torch.Tensor]) -> dict[str, torch.Tensor]:
    x, y = batch
    err = model(x) - y
    return {"total": (err**2).mean(), "mae": err.abs().mean()}


def val_mse(model: nn.Module, epoch: int) -> dict[str, float]:
    data = ToyRegression(16, seed=99)
    return {"mse": float(((model(data.x) - data.y) ** 2).mean())}


def parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ckpt-dir", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--live-dir", type=Path)
    ap.add_argument("--model", choices=("linear", "mlp"), default="mlp")
    ap.add_argument("--samples", type=int, default=14)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--ckpt-every", type=int, default=3)
    ap.add_argument("--augment", action="store_true")
    ap.add_argument("--kill-at-step", type=int, default=0)
    ap.add_argument("--nproc", type=int, default=1)
    ap.add_argument("--port", type=int)
    return ap.parse_args(argv)


def toy_schedule(args: argparse.Namespace) -> TrainSchedule:
    return TrainSchedule(
        epochs=args.epochs,
        batch_size=args.batch,
        lr=0.02,
        milestones=(1, 2),
        gamma=0.5,
        checkpoint_every=args.ckpt_every,
        log_every=2,
        num_workers=args.workers,
        seed=11,
        grad_clip=5.0,
    )


def train(args: argparse.Namespace, on_step: Callable[[StepInfo], None] | None = None) -> FitResult:
    """The job itself; also called in-process by the tests (``on_step`` for in-process interrupts)."""
    seed_everything(7)
    model = build_model(args.model)

    def kill_at(info: StepInfo) -> None:
        if info.step == args.kill_at_step:
            os.kill(os.getpid(), signal.SIGKILL)  # no cleanup at all, like a crash or OOM kill

    result = fit(
        model,
        ToyRegression(args.samples),
        mse_loss,
        toy_schedule(args),
        args.ckpt_dir,
        logger=MetricLogger(args.live_dir) if args.live_dir else None,
        val_fn=val_mse,
        augment=jitter if args.augment else None,
        on_step=kill_at if args.kill_at_step else on_step,
    )
    if is_main_process():
        save_model(args.out, result.model, meta={"model": args.model, "step": result.step})
    return result


def run_job(argv: list[str], log: Path, timeout: float = 150.0) -> int:
    """Run this job in a subprocess (own process group), output appended to ``log``; its exit status.

    Output goes to a file, not a pipe, since DataLoader workers of a killed job may outlive it
    briefly. On timeout the whole process group (torchrun and its workers too) is killed.
    """
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            [sys.executable, __file__, *argv], stdout=out, stderr=out, start_new_session=True
        )
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise


def main(argv: list[str]) -> int:
    args = parse(argv)
    return run_maybe_distributed(args.nproc, lambda: train(args), master_port=args.port, timeout=120)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
