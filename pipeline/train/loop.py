"""The shared training loop: :func:`fit` a model to a dataset on a :class:`TrainSchedule`, resumably.

One loop for every network of the pipeline (stereo, segmentation, detector): the caller supplies the
model, a map-style dataset, and a loss function returning named scalar losses with a ``"total"``.
Adam (:mod:`pipeline.train.optim`, or any optimizer from ``optimizer_factory``) with a step-wise LR
decay at epoch milestones (like ``MultiStepLR``, stepped after each epoch), optional gradient-norm
clipping, DDP when started under ``torchrun``, a checkpoint every ``checkpoint_every`` steps and at every
epoch end, dvclive logs.

Reproducibility: the data order, each sample's augmentation, the global RNGs of each step (Python,
NumPy, torch: dropout, and sample fetching when ``num_workers=0``) and each validation pass are
seeded from keys (see :mod:`pipeline.train.seeding`) rather than from RNG state carried along. So a
checkpoint needs no RNG snapshots -- only the weights, optimizer, scheduler and the position (step,
epoch, batch within the epoch) -- and a run killed at any point and started again with the same
arguments resumes from ``checkpoint_dir/last.pt`` and ends with bitwise the same weights as an
uninterrupted run on CPU, for any ``num_workers``. One exception: a dataset that draws from global
RNG *inside worker processes* is reproducible for a fixed ``num_workers`` but not across a resume;
such randomness belongs in the ``augment`` hook, which gets a keyed generator. The model's initial
weights are the caller's (call :func:`~pipeline.train.seeding.seed_everything` before building it).
"""

from __future__ import annotations

import copy
import json
import math
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import Dataset

from pipeline.progress import EpochLog
from pipeline.train.checkpoint import (
    CHECKPOINT_FORMAT,
    FORMAT_VERSION,
    atomic_torch_save,
    check_state_dict,
    read_archive,
)
from pipeline.train.data import Augment, EpochBatchSampler, KeyedDataset, batches_per_epoch, make_loader
from pipeline.train.distributed import DistContext, all_reduce_mean, broadcast_from_main, distributed_context
from pipeline.train.errors import CheckpointError
from pipeline.train.live import MetricLogger
from pipeline.train.optim import Adam, LambdaSchedule, MultiStepSchedule, Optimizer, Schedule
from pipeline.train.seeding import STREAM_STEP, STREAM_VAL, derive_seed, deterministic_mode, seed_everything

LossFn = Callable[[nn.Module, Any], Mapping[str, torch.Tensor | float]]
Report = str | Callable[..., EpochLog] | None  # fit's epoch lines: a label, a factory, or None (silent)
ValFn = Callable[[nn.Module, int], Mapping[str, float]]
OptimizerFactory = Callable[[list[nn.Parameter], float], Optimizer]
CHECKPOINT_NAME = "last.pt"
_END = object()  # end of an epoch's batches
LR_SCHEDULES = ("step", "cosine")
_CHECKPOINT_KEYS = ("model", "optimizer", "scheduler", "progress", "run", "history")


@dataclass(frozen=True)
class TrainSchedule:
    """How to train. The paper's stereo schedule is ``TrainSchedule(epochs=375, batch_size=32,
    lr=5e-4, milestones=(125, 187, 250), gamma=0.5)``.

    ``batch_size`` is the global batch (split evenly over DDP ranks); ``milestones`` are epoch counts
    after which the LR is multiplied by ``gamma``; ``checkpoint_every`` is in optimizer steps (0: only
    at epoch ends); ``log_every`` in steps (the logged train losses are means over the window);
    ``grad_clip`` is a max total gradient L2 norm (None: no clipping); ``ema_decay`` keeps an
    exponential moving average of the weights (``ema = d * ema + (1 - d) * w`` after every step;
    floating-point buffers such as batch-norm statistics likewise, counters are copied), which is then
    what validation sees and what ``fit`` returns -- it evens out
    the step-to-step noise of small batches; ``deterministic`` selects
    deterministic kernels (:func:`pipeline.train.seeding.deterministic_mode`, warn-only).
    ``warmup_steps`` > 0 or ``lr_schedule="cosine"`` switch to a per-step LR (:meth:`lr_factor`):
    a linear warm-up, then the milestones (``"step"``) or a cosine decay to 0 over the remaining steps.
    """

    epochs: int
    batch_size: int
    lr: float
    milestones: tuple[int, ...] = ()
    gamma: float = 0.5
    checkpoint_every: int = 0
    log_every: int = 1
    num_workers: int = 0
    seed: int = 0
    grad_clip: float | None = None
    ema_decay: float | None = None
    shuffle: bool = True
    drop_last: bool = False
    deterministic: bool = True
    warmup_steps: int = 0
    lr_schedule: str = "step"

    def __post_init__(self) -> None:
        object.__setattr__(self, "milestones", tuple(self.milestones))  # accept lists from configs
        problems = []
        if self.epochs < 1 or self.batch_size < 1 or self.log_every < 1:
            problems.append("epochs, batch_size and log_every must be >= 1")
        if not (self.lr > 0 and self.gamma > 0):
            problems.append("lr and gamma must be > 0")
        if list(self.milestones) != sorted(set(self.milestones)) or any(m < 1 for m in self.milestones):
            problems.append("milestones must be strictly increasing positive epoch counts")
        if self.checkpoint_every < 0 or self.num_workers < 0 or self.seed < 0:
            problems.append("checkpoint_every, num_workers and seed must be >= 0")
        if self.grad_clip is not None and not self.grad_clip > 0:
            problems.append("grad_clip must be > 0 or None")
        if self.ema_decay is not None and not 0 < self.ema_decay < 1:
            problems.append("ema_decay must be in (0, 1) or None")
        if self.warmup_steps < 0 or self.lr_schedule not in LR_SCHEDULES:
            problems.append(f"warmup_steps must be >= 0 and lr_schedule one of {LR_SCHEDULES}")
        if problems:
            raise ValueError(f"invalid TrainSchedule {self}: " + "; ".join(problems))

    def trajectory_settings(self) -> dict[str, Any]:
        """The fields that change the weights a run ends with (a resume must match them)."""
        keep = ("batch_size", "lr", "milestones", "gamma", "seed", "grad_clip", "ema_decay", "shuffle", "drop_last")
        settings = {k: v for k, v in asdict(self).items() if k in keep}
        settings["milestones"] = list(self.milestones)
        if self.per_step_lr:  # only then: older checkpoints of the epoch-wise schedule still resume
            settings.update(warmup_steps=self.warmup_steps, lr_schedule=self.lr_schedule, epochs=self.epochs)
        return settings

    @property
    def per_step_lr(self) -> bool:
        """Whether the LR follows a per-step schedule (warm-up or cosine) instead of epoch milestones."""
        return self.warmup_steps > 0 or self.lr_schedule != "step"

    def lr_factor(self, step: int, steps_per_epoch: int) -> float:
        """LR multiplier for optimizer step ``step`` (0-based) of a per-step schedule: a linear warm-up
        over ``warmup_steps``, times ``gamma`` per milestone passed (``"step"``) or a cosine from 1 to 0
        over the steps after the warm-up (``"cosine"``)."""
        warm = min(1.0, (step + 1) / self.warmup_steps) if self.warmup_steps > 0 else 1.0
        if self.lr_schedule == "cosine":
            total = max(1, self.epochs * steps_per_epoch - self.warmup_steps)
            t = min(1.0, max(0, step - self.warmup_steps) / total)
            return warm * 0.5 * (1.0 + math.cos(math.pi * t))
        epoch = step // max(1, steps_per_epoch)
        return warm * self.gamma ** sum(1 for m in self.milestones if epoch >= m)


@dataclass(frozen=True)
class StepInfo:
    """Passed to ``on_step`` after every optimizer step (and any checkpoint of that step)."""

    step: int  # optimizer steps done
    epoch: int  # index of the epoch being trained
    position: int  # batches of this epoch done
    losses: dict[str, float]  # this step's losses, averaged over ranks
    lr: float


@dataclass(frozen=True)
class FitResult:
    """The trained (bare, not DDP-wrapped) model -- the weight average when ``ema_decay`` is set --
    and what happened."""

    model: nn.Module
    step: int
    epochs_done: int
    history: list[dict[str, float]]  # per epoch: epoch, step, lr, train_epoch/<loss>, val/<metric>
    resumed_from_step: int | None
    checkpoint_path: Path


@dataclass
class _Progress:
    step: int = 0
    epoch: int = 0
    position: int = 0
    epoch_sums: dict[str, float] = field(default_factory=dict)
    epoch_count: int = 0
    window_sums: dict[str, float] = field(default_factory=dict)
    window_count: int = 0

    def add(self, values: Mapping[str, float]) -> None:
        for k, v in values.items():
            self.epoch_sums[k] = self.epoch_sums.get(k, 0.0) + v
            self.window_sums[k] = self.window_sums.get(k, 0.0) + v
        self.epoch_count += 1
        self.window_count += 1


@dataclass
class _Run:
    """Everything one call of fit works with (internal)."""

    model: nn.Module
    wrapped: nn.Module
    optimizer: Optimizer
    scheduler: Schedule
    schedule: TrainSchedule
    ctx: DistContext
    settings: dict[str, Any]
    path: Path
    logger: MetricLogger | None  # None on ranks other than 0
    ema: nn.Module | None = None  # moving average of the weights (schedule.ema_decay)
    val_prefix: str = "val/"
    progress: _Progress = field(default_factory=_Progress)
    history: list[dict[str, float]] = field(default_factory=list)
    saved_log: dict[str, str] | None = None  # the log folder's files when the resumed checkpoint was written
    reporter: EpochLog | None = None  # the epoch lines, on rank 0


def move_to(obj: Any, device: torch.device) -> Any:
    """``obj`` with every tensor inside (dicts, lists, tuples, named tuples) moved to ``device``."""
    if isinstance(obj, torch.Tensor):
        return obj.to(device, non_blocking=True)
    if isinstance(obj, Mapping):
        return {k: move_to(v, device) for k, v in obj.items()}
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        return type(obj)(*(move_to(v, device) for v in obj))
    if isinstance(obj, (list, tuple)):
        return type(obj)(move_to(v, device) for v in obj)
    return obj


def trainable(params: Iterable[nn.Parameter]) -> list[nn.Parameter]:
    """The parameters that require grad (what the optimizer is built on and clipping acts on)."""
    return [q for q in params if q.requires_grad]


def _adam(params: list[nn.Parameter], lr: float) -> Optimizer:
    return Adam(params, lr=lr)


def _save(run: _Run) -> None:
    if not run.ctx.is_main:
        return
    p = run.progress
    atomic_torch_save(
        {
            "format": CHECKPOINT_FORMAT,
            "version": FORMAT_VERSION,
            "model": run.model.state_dict(),
            "optimizer": run.optimizer.state_dict(),
            "scheduler": run.scheduler.state_dict(),
            "progress": asdict(p),
            "run": run.settings,
            "world_size": run.ctx.world_size,
            "history": run.history,
            "ema": None if run.ema is None else run.ema.state_dict(),
            "log": None if run.logger is None else run.logger.snapshot(),
        },
        run.path,
    )


def _update_ema(run: _Run) -> None:
    if run.ema is None or run.schedule.ema_decay is None:
        return
    d = run.schedule.ema_decay
    with torch.no_grad():
        for avg, w in zip(run.ema.parameters(), run.model.parameters(), strict=True):
            avg.mul_(d).add_(w.detach(), alpha=1.0 - d)
        for avg_b, b in zip(run.ema.buffers(), run.model.buffers(), strict=True):
            if avg_b.is_floating_point():  # e.g. batch-norm statistics: averaged like the weights
                avg_b.mul_(d).add_(b, alpha=1.0 - d)
            else:  # counters
                avg_b.copy_(b)


def _restore(run: _Run, restart_on_mismatch: bool) -> int | None:
    """Load ``run.path`` into the run if it exists; the step resumed from, or None for a fresh start."""
    if not run.path.exists():
        return None
    data = read_archive(run.path, CHECKPOINT_FORMAT)
    absent = [k for k in _CHECKPOINT_KEYS if k not in data]
    if absent:
        raise CheckpointError(run.path, f"training checkpoint lacks {', '.join(absent)}")
    saved = data["run"]
    diffs = [
        f"{k}: checkpoint {saved.get(k)!r}, now {v!r}" for k, v in run.settings.items() if saved.get(k) != v
    ]
    if diffs:
        msg = (
            "written by a run with other settings (" + "; ".join(diffs) + "); delete it or use the same ones"
        )
        if restart_on_mismatch:
            warnings.warn(f"{run.path}: {msg} -- starting afresh", stacklevel=3)
            return None
        raise CheckpointError(run.path, msg)
    check_state_dict(run.model, data["model"], run.path)
    try:  # everything else before the weights, so a misfit leaves the caller's model untouched
        progress = _Progress(**data["progress"])
        run.optimizer.load_state_dict(data["optimizer"])
        run.scheduler.load_state_dict(data["scheduler"])
    except (TypeError, ValueError, KeyError, RuntimeError) as err:
        raise CheckpointError(
            run.path, f"progress, optimizer or scheduler state does not fit: {err}"
        ) from err
    if run.ema is not None:
        if data.get("ema") is None:
            raise CheckpointError(run.path, "training checkpoint has no weight average (ema_decay was off)")
        check_state_dict(run.ema, data["ema"], run.path)
        run.ema.load_state_dict(data["ema"])
    run.model.load_state_dict(data["model"])
    run.progress = progress
    run.history = list(data["history"])
    run.saved_log = data.get("log")  # absent from checkpoints written before logs were kept
    return run.progress.step


def _step_values(losses: Mapping[str, Any], run: _Run) -> tuple[torch.Tensor, dict[str, float]]:
    """The total loss tensor and all losses as floats averaged over ranks; errors for bad losses."""
    p = run.progress
    if not isinstance(losses, Mapping) or "total" not in losses:
        raise ValueError(f"loss_fn must return a mapping with a 'total' entry, got {type(losses).__name__}")
    total = losses["total"]
    if not isinstance(total, torch.Tensor) or total.numel() != 1 or not total.requires_grad:
        raise ValueError("loss_fn's 'total' must be a scalar tensor that requires grad")
    names = sorted(losses)
    raw = [float(v.detach()) if isinstance(v, torch.Tensor) else float(v) for v in (losses[k] for k in names)]
    values = dict(zip(names, all_reduce_mean(raw, run.ctx), strict=True))
    if not all(math.isfinite(v) for v in values.values()):
        raise FloatingPointError(f"non-finite loss at step {p.step + 1} (epoch {p.epoch}): {values}")
    return total, values


def _train_epoch(
    run: _Run,
    data: KeyedDataset,
    loss_fn: LossFn,
    collate_fn: Any,
    on_step: Callable[[StepInfo], None] | None,
) -> None:
    s, p, ctx = run.schedule, run.progress, run.ctx
    sampler = EpochBatchSampler(
        len(data), s.batch_size, s.seed, p.epoch, p.position, ctx.rank, ctx.world_size, s.shuffle, s.drop_last
    )
    loader = make_loader(data, sampler, s.num_workers, collate_fn, pin_memory=ctx.device.type == "cuda")
    params = trainable(run.model.parameters())
    run.wrapped.train()
    batches = iter(loader)
    while True:
        # Keyed global RNG for this step, set before the fetch: a dataset drawing from global RNG in
        # the main process (num_workers=0), dropout and any other randomness of the step all follow it.
        seed_everything(derive_seed(s.seed, STREAM_STEP, p.step, ctx.rank))
        batch = next(batches, _END)
        if batch is _END:
            break
        total, values = _step_values(loss_fn(run.wrapped, move_to(batch, ctx.device)), run)
        run.optimizer.zero_grad(set_to_none=True)
        total.backward()
        if s.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(params, s.grad_clip)
        run.optimizer.step()
        if s.per_step_lr:
            run.scheduler.step()
        _update_ema(run)
        p.step += 1
        p.position += 1
        p.add(values)
        lr = float(run.optimizer.param_groups[0]["lr"])
        if p.step % s.log_every == 0:
            if run.logger is not None:
                means = {f"train/{k}": v / p.window_count for k, v in p.window_sums.items()}
                run.logger.log(p.step, {**means, "train/lr": lr})
            p.window_sums, p.window_count = {}, 0
        if s.checkpoint_every and p.step % s.checkpoint_every == 0 and p.position < sampler.num_batches:
            _save(run)  # the epoch's last batch is saved by _end_epoch instead
        info = StepInfo(p.step, p.epoch, p.position, values, lr)
        if run.reporter is not None:
            run.reporter.on_step(info)
        if on_step is not None:
            on_step(info)


def _end_epoch(run: _Run, val_fn: ValFn | None) -> None:
    p = run.progress
    record: dict[str, float] = {
        "epoch": p.epoch,
        "step": p.step,
        "lr": float(run.optimizer.param_groups[0]["lr"]),
    }
    record.update({f"train_epoch/{k}": v / max(p.epoch_count, 1) for k, v in p.epoch_sums.items()})
    if not run.schedule.per_step_lr:
        run.scheduler.step()
    if val_fn is not None:
        metrics = None
        if run.ctx.is_main:
            seed_everything(derive_seed(run.schedule.seed, STREAM_VAL, p.epoch))
            evaluated = run.ema if run.ema is not None else run.model
            evaluated.eval()
            with torch.no_grad():
                metrics = {f"{run.val_prefix}{k}": float(v) for k, v in val_fn(evaluated, p.epoch).items()}
            run.model.train()
        record.update(broadcast_from_main(metrics, run.ctx))
    run.history.append(record)
    if run.reporter is not None:
        val = {k.removeprefix(run.val_prefix): v for k, v in record.items() if k.startswith(run.val_prefix)}
        run.reporter.on_epoch(p.epoch, val, loss=record.get("train_epoch/total"))
    if run.logger is not None:
        run.logger.log(p.step, {k: v for k, v in record.items() if k != "step"})
    p.epoch, p.position, p.epoch_sums, p.epoch_count = p.epoch + 1, 0, {}, 0
    _save(run)


def fit(
    model: nn.Module,
    dataset: Dataset[Any],
    loss_fn: LossFn,
    schedule: TrainSchedule,
    checkpoint_dir: Path,
    logger: MetricLogger | None = None,
    val_fn: ValFn | None = None,
    optimizer_factory: OptimizerFactory | None = None,
    collate_fn: Callable[[list[Any]], Any] | None = None,
    augment: Augment | None = None,
    device: str | torch.device = "cpu",
    on_step: Callable[[StepInfo], None] | None = None,
    resume: bool = True,
    restart_on_mismatch: bool = False,
    run_key: Mapping[str, Any] | None = None,
    find_unused_parameters: bool = False,
    val_prefix: str = "val/",
    report: Report = "train",
) -> FitResult:
    """Train ``model`` on ``dataset`` following ``schedule``; resume from ``checkpoint_dir/last.pt``.

    ``loss_fn(model, batch)`` gets the (possibly DDP-wrapped) model in train mode and a collated
    batch on the device, calls ``model(...)`` and returns scalar losses, ``"total"`` being the one
    optimised; all are logged as ``train/<name>``. ``val_fn(model, epoch)`` runs on rank 0 after each
    epoch, in eval mode under ``torch.no_grad()``, and returns metrics logged as ``val/<name>``.
    ``augment(sample, rng)`` transforms each sample with its own keyed NumPy generator.
    ``optimizer_factory(params, lr)`` defaults to Adam. ``device``: "cpu", "cuda" or "auto".
    A checkpoint written with other trajectory settings (the schedule's, the dataset length, and
    ``run_key``: a JSON-compatible dict for what else must match, e.g. the stage's model and data
    params) is an error, or ignored with a warning when ``restart_on_mismatch``; ``resume=False``
    always starts afresh (overwriting it). ``find_unused_parameters`` is passed to DDP.
    ``val_prefix`` names the validation metrics in the history and logs (default ``val/``).
    ``report``: rank 0 prints one line per epoch (and shows a bar over the steps on a terminal), an
    :class:`~pipeline.progress.EpochLog` labelled with the string given, or made by a factory called
    as ``report(total_steps=, epochs=, start_step=)``; None prints nothing.
    """
    try:
        key = json.loads(json.dumps(dict(run_key or {})))  # normalised: tuples become lists
    except (TypeError, ValueError) as err:
        raise ValueError(f"run_key must be JSON-compatible: {err}") from err
    data = KeyedDataset(dataset, schedule.seed, augment)
    if batches_per_epoch(len(data), schedule.batch_size, schedule.drop_last) == 0:
        raise ValueError(f"{len(data)} samples make no batch of {schedule.batch_size} with drop_last")
    with (
        distributed_context(device) as ctx,
        deterministic_mode(schedule.deterministic, cuda=ctx.device.type == "cuda"),
    ):
        model.to(ctx.device)
        optimizer = (optimizer_factory or _adam)(trainable(model.parameters()), schedule.lr)
        scheduler: Schedule
        if schedule.per_step_lr:
            per_epoch = batches_per_epoch(len(data), schedule.batch_size, schedule.drop_last)
            scheduler = LambdaSchedule(optimizer, lambda k: schedule.lr_factor(k, per_epoch))
        else:
            scheduler = MultiStepSchedule(optimizer, list(schedule.milestones), schedule.gamma)
        settings = {**schedule.trajectory_settings(), "num_samples": len(data), "run_key": key}
        path = Path(checkpoint_dir) / CHECKPOINT_NAME
        main_logger = logger if ctx.is_main else None
        run = _Run(
            model, model, optimizer, scheduler, schedule, ctx, settings, path, main_logger, val_prefix=val_prefix
        )
        if schedule.ema_decay is not None:
            run.ema = copy.deepcopy(model).requires_grad_(False)
        resumed = _restore(run, restart_on_mismatch) if resume else None
        if ctx.distributed:
            ids = [ctx.device.index] if ctx.device.type == "cuda" else None
            run.wrapped = DistributedDataParallel(
                model, device_ids=ids, find_unused_parameters=find_unused_parameters
            )
        if main_logger is not None:
            if resumed is not None and run.saved_log:
                main_logger.restore(run.saved_log)  # the rows DVC removed with the stage's outputs
            main_logger.open(resume_step=resumed)
        if ctx.is_main and report is not None:
            steps = schedule.epochs * batches_per_epoch(len(data), schedule.batch_size, schedule.drop_last)
            make = partial(EpochLog, label=report) if isinstance(report, str) else report
            run.reporter = make(total_steps=steps, epochs=schedule.epochs, start_step=run.progress.step)
        try:
            while run.progress.epoch < schedule.epochs:
                _train_epoch(run, data, loss_fn, collate_fn, on_step)
                _end_epoch(run, val_fn)
        finally:
            if run.reporter is not None:
                run.reporter.close()
            if main_logger is not None:
                main_logger.close()
    final = run.ema if run.ema is not None else model
    return FitResult(final, run.progress.step, run.progress.epoch, run.history, resumed, path)
