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
import shutil
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.eval.stereo import StereoEvaluator
from pipeline.geometry.frames import disparity_to_depth, focal_length, stereo_baseline
from pipeline.progress import EpochLog
from pipeline.stereo import HD3Stereo, StereoNetConfig, load_hd3_checkpoint, read_hd3_checkpoint, stereo_loss
from pipeline.stereo.inference import predict_disparity
from pipeline.stereo.persist import save_stereo_model
from pipeline.stereo.training_data import StereoFrameSet, augment_sample
from pipeline.store import FRAMES, StoreReader
from pipeline.train import (
    MetricLogger,
    TrainSchedule,
    derive_seed,
    distributed_context,
    fit,
    is_main_process,
    run_maybe_distributed,
    seed_everything,
)
from pipeline.train.loop import CHECKPOINT_NAME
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

#: Prefix of the per-epoch validation metrics in the training logs. They use the *completed* depth
#: GT on the first ``profile.stereo.val_frames`` val frames, unlike data/metrics/stereo.json (sparse
#: LiDAR GT on every val frame), hence their own name.
VAL_PREFIX = "val_dense/"
STREAM_SPLIT_PHASE = 21  # seed stream of the split phase after shared epochs (its own batch order)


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


def make_loss(stereo: StereoConfig, levels: slice = slice(None)) -> Any:
    """The training loss; ``levels`` (:func:`decoded_levels`) picks the level weights of the decoded levels."""
    loss_cfg = stereo.loss
    level_weights = list(loss_cfg.level_weights[levels])

    def loss_fn(model: torch.nn.Module, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        out = model(batch["left"], batch["right"], batch["fg"])
        valid = batch["disparity"] > 0
        lam = loss_cfg.lambda_fg
        if lam is None:  # uniform over valid pixels: weight the two terms by their pixel shares
            lam = float((batch["fg"] * valid).sum() / valid.sum().clamp(min=1))
        return stereo_loss(out, batch["disparity"], batch["fg"], lambda_fg=lam, alpha=loss_cfg.alpha,
                           focal_u=batch["focal_u"], baseline=batch["baseline"], P2=batch["P2"],
                           level_weights=level_weights, pc_beta=loss_cfg.pc_beta,
                           decomposition=loss_cfg.decomposition,  # type: ignore[arg-type]
                           fg_depth_weight=loss_cfg.fg_depth_weight)  # fmt: skip

    return loss_fn


def make_validation(val: StereoFrameSet, far_depth: float, level_frames: int = 0, progress: Any = None,
                    d1_abs_px: float = 3.0, d1_rel: float = 0.05) -> Any:  # fmt: skip
    """Per-epoch validation on ``val`` against its completed-depth GT: ``epe``, ``d1``, ``absrel_fg``,
    ``absrel_fg_far``, and for the first ``level_frames`` frames the EPE of every pyramid level's
    composed disparity (``level{l}_epe``, full resolution), the diagnostic of which levels learn.
    ``progress(epoch, metrics)`` is called with the result (the stage's epoch line)."""

    def val_fn(model: torch.nn.Module, epoch: int) -> dict[str, float]:
        device = next(model.parameters()).device
        ev = StereoEvaluator(far_depth=far_depth, d1_abs_px=d1_abs_px, d1_rel=d1_rel)
        level_err: dict[int, list[float]] = {}
        for i in range(len(val)):
            s = val[i]
            disp, conf, _, levels = predict_disparity(model, s["left"], s["right"], s["fg"], device,  # type: ignore[arg-type]
                                                      return_levels=True)  # fmt: skip
            fu, b = focal_length(s["calib"])[0], stereo_baseline(s["calib"])
            gt_depth = disparity_to_depth(s["disparity"], fu, b)  # the completed GT, as disparity was made
            ev.add(disp, conf, gt_depth, s["fg"], fu, b)
            if i < level_frames:
                ok = s["disparity"] > 0
                for lvl, d in enumerate(levels):
                    level_err.setdefault(lvl, []).extend(np.abs(d[ok] - s["disparity"][ok]).tolist())
        r = ev.result()
        out = {"epe": r["epe"], "d1": r["d1"], "epe_fg": r["epe_subsets"]["fg"], "d1_fg": r["d1_subsets"]["fg"],
               "absrel_fg": r["absrel"]["fg"], "absrel_fg_far": r["absrel"]["fg_far"],
               "spearman_fg": r["confidence"]["spearman"]}  # fmt: skip
        out.update({f"level{lvl}_epe": float(np.mean(e)) for lvl, e in level_err.items() if e})
        if progress is not None:
            progress(epoch, out)
        return out

    return val_fn


class EpochReporter(EpochLog):
    """train_stereo's epoch line (:class:`~pipeline.progress.EpochLog`, what fit prints on rank 0):
    step, mean train loss, validation EPE in px, elapsed and estimated remaining time, each level's EPE."""

    def __init__(self, total_steps: int, epochs: int, stream: Any = None, label: str = "",
                 start_step: int | None = None) -> None:  # fmt: skip
        super().__init__(total_steps, epochs, label=label, stream=stream, start_step=start_step)

    def format_line(self, epoch: int, loss: float, metrics: Any, elapsed: float, left: float) -> str:
        line = (f"{self.label + ' ' if self.label else ''}epoch {epoch + 1}/{self.epochs}  step {self.step}/{self.total_steps}  loss {loss:.4f}  "
                f"{VAL_PREFIX}epe {metrics.get('epe', float('nan')):.3f} px  "
                f"{VAL_PREFIX}epe_fg {metrics.get('epe_fg', float('nan')):.3f} px  "
                f"elapsed {elapsed:.0f} s  left ~{left:.0f} s")  # fmt: skip
        levels = [f"{metrics[k]:.2f}" for k in sorted(metrics) if k.startswith("level")]
        if levels:
            line += "  level EPE " + "/".join(levels)
        return line


def _schedule(tcfg: StereoTrainConfig, epochs: int, seed: int) -> TrainSchedule:
    return TrainSchedule(
        epochs=epochs, batch_size=tcfg.batch_size, lr=tcfg.lr, milestones=tuple(tcfg.milestones),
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
    seed_everything(seed)
    config = net_config(stereo, tcfg)
    shared_epochs, split_epochs = phase_epochs(config, tcfg)
    # with shared epochs, phase 1 trains this single-decoder model and phase 2 the split one from it
    model = HD3Stereo(replace(config, split=False) if shared_epochs else config)
    if stereo.init_checkpoint:
        load_hd3_checkpoint(model, read_hd3_checkpoint(stereo.init_checkpoint))
    if stereo.sync_split_decoders:
        model.sync_split_decoders()
    train_set = StereoFrameSet(paths.frames, paths.depth_gt, paths.masks_gt, "train", classes)
    n_val = len(StereoFrameSet(paths.frames, paths.depth_gt, paths.masks_gt, "val", classes))
    val_set = StereoFrameSet(paths.frames, paths.depth_gt, paths.masks_gt, "val", classes,
                             indices=list(range(min(tcfg.val_frames, n_val))))  # fmt: skip
    ckpt_dir = Path(paths.checkpoints_dir) / f"stereo_{group}"
    run_key = {"group": group, "classes": classes, "stereo": dataclasses.asdict(stereo),
               "profile": dataclasses.asdict(tcfg), "far_depth": ev.far_depth,
               "train_frames": StoreReader(paths.frames, FRAMES).split("train").frame_ids}  # fmt: skip
    main = is_main_process()
    loss_fn = make_loss(stereo, decoded_levels(tcfg))
    log_dir = Path(paths.logs_dir) / f"stereo_{group}"

    def run_phase(net: HD3Stereo, epochs: int, phase: str, phase_seed: int, ckpt: Path, offset: tuple[int, int],
                  log: bool = True) -> Any:  # fmt: skip
        return fit(
            net, train_set, loss_fn, _schedule(tcfg, epochs, phase_seed), ckpt,
            logger=MetricLogger(log_dir, step_offset=offset[0], epoch_offset=offset[1]) if main and log else None,
            val_fn=make_validation(val_set, ev.far_depth, tcfg.level_diagnostic_frames,
                                   None, ev.d1_abs_px, ev.d1_rel),
            augment=partial(augment_sample, crop=(tcfg.crop[0], tcfg.crop[1]), swap_flip=tcfg.swap_flip),
            device=tcfg.device, run_key={**run_key, "phase": phase},
            restart_on_mismatch=True, val_prefix=VAL_PREFIX, report=partial(EpochReporter, label=phase),
        )  # fmt: skip

    history: list[dict[str, Any]] = []
    steps = 0
    with distributed_context(tcfg.device):  # both phases in one process group under torchrun
        if shared_epochs:
            # once the split phase has a checkpoint the shared one is complete: restoring it must not cut
            # the split phase's rows from the log
            split_started = (ckpt_dir / "split" / CHECKPOINT_NAME).exists()
            first = run_phase(model, shared_epochs, "shared", seed, ckpt_dir / "shared", (0, 0), log=not split_started)
            model = HD3Stereo(config)
            model.load_shared_decoder(first.model)  # type: ignore[arg-type]
            history += [{**h, "phase": "shared"} for h in first.history]
            steps = first.step
            result = run_phase(model, split_epochs, "split", derive_seed(seed, STREAM_SPLIT_PHASE), ckpt_dir / "split",
                               (steps, shared_epochs))  # fmt: skip
            history += [{**h, "epoch": h["epoch"] + shared_epochs, "step": h["step"] + steps, "phase": "split"}
                        for h in result.history]  # fmt: skip
        else:
            result = run_phase(model, split_epochs, "split" if config.split else "single", seed, ckpt_dir, (0, 0))
            history += result.history
        steps += result.step
    if main:
        save_stereo_model(Path(paths.stereo_models) / f"{group}.pt", result.model, config,  # type: ignore[arg-type]
                          {"group": group, "classes": classes, "steps": steps, "shared_epochs": shared_epochs,
                           "history": history})  # fmt: skip
        shutil.rmtree(ckpt_dir, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--group", required=True, help="class group (a key of params class_groups)")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    profile = load_section(params, "profile", ProfileConfig)
    return run_maybe_distributed(profile.stereo.nproc, lambda: train(args.group, params))


if __name__ == "__main__":
    raise SystemExit(main())
