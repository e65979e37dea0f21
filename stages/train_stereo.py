"""Stage train_stereo@<group>: train the (split) HD3 stereo network for one class group.

    python -m stages.train_stereo --group car      # reads params.yaml: stereo, profile.stereo, seed,
                                                   # class_groups.car, stereo_eval (far_depth, D1)

Writes ``paths.stereo_models``/<group>.pt and dvclive logs under ``paths.logs_dir``/stereo_<group>.
The logs' per-epoch validation metrics are named ``val_dense/*``: completed-depth GT on the first
``profile.stereo.val_frames`` val frames, not the numbers of ``stereo.json`` (sparse LiDAR, all of
val); ``val_dense/level<l>_epe`` is the EPE of each pyramid level's composed disparity (coarse to
fine, full resolution) on the first ``level_diagnostic_frames`` of them. Progress: a bar on a
terminal, and a line per epoch (step, loss, validation EPE, time left) on stderr in any case.
Checkpoints go to ``paths.checkpoints_dir``/stereo_<group>: a killed run restarted with the same
params resumes there; a finished run removes them. With ``profile.stereo.nproc`` > 1 the stage
re-launches itself under torchrun (DistributedDataParallel).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from pipeline.stereo.model import StereoNetConfig
from pipeline.stereo.training import LossFn, StereoValidation, make_loss, train_stereo
from pipeline.train import TrainSchedule, run_maybe_distributed
from stages.config import (
    ParamsError,
    PathsConfig,
    ProfileConfig,
    StereoConfig,
    StereoEvalConfig,
    StereoTrainConfig,
    load_section,
    read_class_group,
    read_params,
    read_seed,
    stage_parser,
)


def decoded_levels(train: StereoTrainConfig) -> slice:
    """The pyramid levels the network decodes, as a slice of the per-level lists of the stereo group
    (``corr_range``, ``level_weights``): ``first_level`` skips coarse levels, ``levels`` keeps that
    many from there (None: down to the finest)."""
    stop = None if train.levels is None else train.first_level + train.levels
    return slice(train.first_level, stop)


def net_config(stereo: StereoConfig, train: StereoTrainConfig) -> StereoNetConfig:
    """The network: structure from the stereo group, size from the profile (``profile.stereo``): its
    ``first_level`` and ``levels`` pick the decoded levels of ``stereo.model.corr_range``, e.g. 5 of the
    published 6 for a stride-4 output at half the training cost."""
    return StereoNetConfig(
        width=train.width, split=stereo.model.split, corr_range=tuple(stereo.model.corr_range[decoded_levels(train)]),
        tree_levels=tuple(train.tree_levels), decoder_channels=train.decoder_channels,
        confidence=stereo.model.confidence,  # type: ignore[arg-type]
        fuse_embeddings=stereo.model.fuse_embeddings, first_level=train.first_level,
    )  # fmt: skip


def loss_function(stereo: StereoConfig, train: StereoTrainConfig) -> LossFn:
    """The training loss of the stereo group, with the level weights of the decoded levels."""
    loss = stereo.loss
    return make_loss(level_weights=loss.level_weights[decoded_levels(train)], lambda_fg=loss.lambda_fg,
                     alpha=loss.alpha, pc_beta=loss.pc_beta, decomposition=loss.decomposition,
                     fg_depth_weight=loss.fg_depth_weight)  # fmt: skip


def schedule(tcfg: StereoTrainConfig, seed: int) -> TrainSchedule:
    """The whole run's schedule (``profile.stereo``); each phase takes its share of the epochs."""
    return TrainSchedule(
        epochs=tcfg.epochs, batch_size=tcfg.batch_size, lr=tcfg.lr, milestones=tuple(tcfg.milestones),
        gamma=tcfg.gamma, checkpoint_every=tcfg.checkpoint_every, log_every=tcfg.log_every,
        num_workers=tcfg.num_workers, seed=seed, grad_clip=tcfg.grad_clip, ema_decay=tcfg.ema_decay,
        drop_last=True, warmup_steps=tcfg.warmup_steps, lr_schedule=tcfg.lr_schedule,
    )  # fmt: skip


def phase_epochs(config: StereoNetConfig, tcfg: StereoTrainConfig) -> tuple[int, int]:
    """(shared, split) epochs: a split model trains its first ``shared_epochs`` with one decoder; a
    single-decoder model trains all ``epochs`` in one phase (it is all shared)."""
    shared = tcfg.shared_epochs if config.split else 0
    if not 0 <= shared < tcfg.epochs:
        raise ParamsError(f"params key 'profile.stereo.shared_epochs' must be in 0..{tcfg.epochs - 1} "
                          f"(profile.stereo.epochs - 1), got {tcfg.shared_epochs}")  # fmt: skip
    return shared, tcfg.epochs - shared


def train(group: str, params: dict[str, Any]) -> None:
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    stereo = load_section(params, "stereo", StereoConfig)
    ev = load_section(params, "stereo_eval", StereoEvalConfig)
    classes = read_class_group(params, group)
    seed = read_seed(params)
    tcfg = profile.stereo
    config = net_config(stereo, tcfg)
    shared_epochs, _ = phase_epochs(config, tcfg)
    train_stereo(
        config, schedule(tcfg, seed), loss_function(stereo, tcfg),
        frames=paths.frames, depth_gt=paths.depth_gt, masks_gt=paths.masks_gt, classes=classes,
        validation=StereoValidation(frames=tcfg.val_frames, far_depth=ev.far_depth, d1_abs_px=ev.d1_abs_px,
                                    d1_rel=ev.d1_rel, level_frames=tcfg.level_diagnostic_frames),
        crop=(tcfg.crop[0], tcfg.crop[1]), swap_flip=tcfg.swap_flip, device=tcfg.device, shared_epochs=shared_epochs,
        checkpoint_dir=Path(paths.checkpoints_dir) / f"stereo_{group}", log_dir=Path(paths.logs_dir) / f"stereo_{group}",
        model_path=Path(paths.stereo_models) / f"{group}.pt",
        run_key={"group": group, "classes": classes, "stereo": dataclasses.asdict(stereo),
                 "profile": dataclasses.asdict(tcfg), "far_depth": ev.far_depth},
        meta={"group": group, "classes": classes},
        init_checkpoint=stereo.init_checkpoint, sync_split_decoders=stereo.sync_split_decoders,
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--group", required=True, help="class group (a key of params class_groups)")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    profile = load_section(params, "profile", ProfileConfig)
    return run_maybe_distributed(profile.stereo.nproc, lambda: train(args.group, params))


if __name__ == "__main__":
    raise SystemExit(main())
