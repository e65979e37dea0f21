"""Shared training loop for every network of the pipeline: seeding, checkpoint/resume, DDP, dvclive logs.

A training stage is a thin script around :func:`fit`::

    from pipeline.train import (MetricLogger, TrainSchedule, fit, is_main_process,
                                run_maybe_distributed, save_model, seed_everything)

    def train(cfg) -> None:
        seed_everything(cfg.seed)                      # before building the model: seeded init
        model = build_model(**cfg.model)
        schedule = TrainSchedule(epochs=375, batch_size=32, lr=5e-4, milestones=(125, 187, 250),
                                 gamma=0.5, checkpoint_every=500, seed=cfg.seed)
        result = fit(model, dataset, loss_fn, schedule, checkpoint_dir=cfg.ckpt_dir,
                     logger=MetricLogger(cfg.live_dir), val_fn=validate, augment=augment,
                     run_key={"model": cfg.model, "data": cfg.data}, restart_on_mismatch=True)
        if is_main_process():
            save_model(cfg.model_path, result.model, meta={"config": cfg.model})

    def main() -> int:
        cfg = load_params()
        return run_maybe_distributed(cfg.nproc, lambda: train(cfg))   # torchrun when nproc > 1

Public API
----------
Loop (:mod:`pipeline.train.loop`)
    ``TrainSchedule(epochs, batch_size, lr, milestones=(), gamma=0.5, checkpoint_every=0,
    log_every=1, num_workers=0, seed=0, grad_clip=None, shuffle=True, drop_last=False,
    deterministic=True)`` -- frozen; ``batch_size`` is the global batch, ``milestones`` epochs after
    which the LR is multiplied by ``gamma``, ``checkpoint_every`` steps (0: epoch ends only).

    ``fit(model, dataset, loss_fn, schedule, checkpoint_dir, logger=None, val_fn=None,
    optimizer_factory=None, collate_fn=None, augment=None, device="cpu", on_step=None, resume=True,
    restart_on_mismatch=False, run_key=None, find_unused_parameters=False) -> FitResult``

    - ``loss_fn(model, batch) -> {"total": tensor, other: tensor | float, ...}``
    - ``val_fn(model, epoch) -> {name: float}`` (rank 0, eval mode, no grad)
    - ``augment(sample, rng: numpy.random.Generator) -> sample`` (keyed per epoch and sample)
    - ``optimizer_factory(params, lr) -> Optimizer`` (default Adam); LR: milestones per epoch
      (or a per-step factor); both in :mod:`pipeline.train.optim`, torch's arithmetic without ``torch.optim``
    - ``on_step(StepInfo(step, epoch, position, losses, lr))`` after each step
    - ``run_key``: JSON-compatible dict (e.g. the stage's model and data params) that a checkpoint
      must match to be resumed, besides the schedule's trajectory settings and the dataset length;
      a mismatch is a ``CheckpointError``, or a fresh start when ``restart_on_mismatch``
    - ``FitResult(model, step, epochs_done, history, resumed_from_step, checkpoint_path)``

Checkpoints and model files (:mod:`pipeline.train.checkpoint`, formats documented there)
    ``fit`` writes ``checkpoint_dir/last.pt`` every ``checkpoint_every`` steps and at each epoch
    end, atomically; started again with the same arguments it resumes from it and ends with bitwise
    the same weights (CPU) as an uninterrupted run. ``save_model(path, model, meta)``,
    ``read_model_meta(path)``, ``load_model(path, model, strict=True) -> meta``,
    ``load_checkpoint(path, model, strict=True)`` (weights of either file kind). Any defective or
    mismatched file raises ``CheckpointError`` (a ``ValueError`` naming the file) before the model
    is touched.

Seeding (:mod:`pipeline.train.seeding`)
    ``seed_everything(seed)``, ``derive_seed(seed, *keys)``, ``make_generator(seed)``,
    ``seed_worker`` (DataLoader ``worker_init_fn``), ``deterministic_mode(enabled, warn_only, cuda)``.

Data order (:mod:`pipeline.train.data`)
    ``EpochBatchSampler``, ``KeyedDataset``: an epoch's batches are a function of (seed, epoch);
    under DDP each global batch is split over the ranks, so the effective batch is ``batch_size``.

Distributed (:mod:`pipeline.train.distributed`)
    ``run_maybe_distributed(nproc, main, program=None, master_port=None, timeout=None) -> int``,
    ``torchrun_command(nproc, program, args, master_port)``, ``current_program()``,
    ``inside_torchrun()``, ``init_distributed(device) -> DistContext``,
    ``distributed_context(device)`` (init for a block, barrier and teardown after),
    ``select_device(request)``, ``is_main_process()``. Under torchrun (``WORLD_SIZE > 1``) ``fit``
    joins the process group (gloo on CPU, NCCL on CUDA), wraps the model in
    ``DistributedDataParallel``, and only rank 0 writes checkpoints and logs. BatchNorm statistics
    stay per rank (no SyncBatchNorm).

Optimizer and LR schedules (:mod:`pipeline.train.optim`)
    ``Adam(params, lr, betas, eps, weight_decay, decoupled_weight_decay=False)``, ``adamw(...)``,
    ``MultiStepSchedule(optimizer, milestones, gamma)``, ``LambdaSchedule(optimizer, factor)``: bitwise
    torch's Adam / AdamW (CPU), ``MultiStepLR`` and ``LambdaLR``, with their state-dict layouts, but no
    import of ``torch._dynamo`` (which ``torch.optim``'s optimizers load when built: 1.3-2.6 s per process).

Logging (:mod:`pipeline.train.live`)
    ``MetricLogger(directory)``: dvclive files only (``metrics.json``, ``plots/metrics/**.tsv``);
    no dvc.yaml, no experiment, no Studio/network. Per step ``train/<loss>`` (window means) and
    ``train/lr``; per epoch ``epoch``, ``lr``, ``train_epoch/<loss>``, ``val/<metric>``.

In ``dvc.yaml`` the checkpoint folder must outlive a killed run for it to resume: DVC deletes a
stage's declared outputs before it re-runs the stage, so the checkpoint folder is no declared output.
The dvclive files are (outputs are never ``persist: true``, which would cost the stage its run-cache
entry): each checkpoint keeps a copy of the log folder, and a resumed ``fit`` writes it back first, so
the history of a killed and resumed run equals an uninterrupted run's.
"""

from pipeline.train.checkpoint import load_checkpoint, load_model, read_model_meta, save_model
from pipeline.train.data import EpochBatchSampler, KeyedDataset
from pipeline.train.distributed import (
    DistContext,
    current_program,
    distributed_context,
    init_distributed,
    inside_torchrun,
    is_main_process,
    print_main,
    run_maybe_distributed,
    select_device,
    torchrun_command,
)
from pipeline.train.errors import CheckpointError
from pipeline.train.live import MetricLogger
from pipeline.train.loop import FitResult, StepInfo, TrainSchedule, fit, move_to
from pipeline.train.seeding import (
    derive_seed,
    deterministic_mode,
    make_generator,
    seed_everything,
    seed_worker,
)

__all__ = [
    "CheckpointError",
    "DistContext",
    "EpochBatchSampler",
    "FitResult",
    "KeyedDataset",
    "MetricLogger",
    "StepInfo",
    "TrainSchedule",
    "current_program",
    "derive_seed",
    "deterministic_mode",
    "distributed_context",
    "fit",
    "init_distributed",
    "inside_torchrun",
    "is_main_process",
    "load_checkpoint",
    "load_model",
    "make_generator",
    "move_to",
    "print_main",
    "read_model_meta",
    "run_maybe_distributed",
    "save_model",
    "seed_everything",
    "seed_worker",
    "select_device",
    "torchrun_command",
]
