"""Training the (split) HD3 stereo network on the stores: the loss, the per-epoch validation, the
progress lines and the one- or two-phase run (:func:`train_stereo`) that stage ``train_stereo`` calls.

A split model may first train ``shared_epochs`` with one decoder (phase ``shared``), which then starts
both split decoders (phase ``split``, its own batch order); a single-phase run is ``split`` or
``single``. Each phase checkpoints in its own folder, so a killed run resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.eval.stereo import StereoEvaluator
from pipeline.geometry.frames import disparity_to_depth, focal_length, stereo_baseline
from pipeline.progress import EpochLog
from pipeline.stereo.checkpoint import load_hd3_checkpoint, read_hd3_checkpoint
from pipeline.stereo.inference import predict_disparity
from pipeline.stereo.losses import stereo_loss
from pipeline.stereo.model import HD3Stereo, StereoNetConfig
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
    seed_everything,
)
from pipeline.train.loop import CHECKPOINT_NAME

#: Prefix of the per-epoch validation metrics in the training logs. They use the *completed* depth
#: GT on the first ``val_frames`` val frames, unlike data/metrics/stereo.json (sparse LiDAR GT on every
#: val frame), hence their own name.
VAL_PREFIX = "val_dense/"
STREAM_SPLIT_PHASE = 21  # seed stream of the split phase after shared epochs (its own batch order)

LossFn = Callable[[torch.nn.Module, dict[str, Any]], dict[str, torch.Tensor]]


def make_loss(*, level_weights: Sequence[float], lambda_fg: float | None, alpha: float, pc_beta: float,
              decomposition: str, fg_depth_weight: float) -> LossFn:  # fmt: skip
    """The training loss (:func:`pipeline.stereo.losses.stereo_loss` of the model's output on a batch).

    ``level_weights``: one per decoded pyramid level (coarse to fine); ``lambda_fg`` None weighs the
    foreground and background terms by their shares of the valid pixels; the rest as in
    :func:`~pipeline.stereo.losses.stereo_loss`."""
    level_weights = list(level_weights)

    def loss_fn(model: torch.nn.Module, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        out = model(batch["left"], batch["right"], batch["fg"])
        valid = batch["disparity"] > 0
        lam = lambda_fg
        if lam is None:  # uniform over valid pixels: weight the two terms by their pixel shares
            lam = float((batch["fg"] * valid).sum() / valid.sum().clamp(min=1))
        return stereo_loss(out, batch["disparity"], batch["fg"], lambda_fg=lam, alpha=alpha,
                           focal_u=batch["focal_u"], baseline=batch["baseline"], P2=batch["P2"],
                           level_weights=level_weights, pc_beta=pc_beta,
                           decomposition=decomposition,  # type: ignore[arg-type]
                           fg_depth_weight=fg_depth_weight)  # fmt: skip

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


@dataclasses.dataclass(frozen=True)
class StereoValidation:
    """What the per-epoch validation measures: the first ``frames`` val frames against their completed
    depth GT, ``far_depth`` (m) the far foreground subset's bound, KITTI D1 thresholds (``d1_abs_px``
    px and ``d1_rel`` of the GT disparity), and the per-level EPE on the first ``level_frames``."""

    frames: int
    far_depth: float
    d1_abs_px: float
    d1_rel: float
    level_frames: int


def train_stereo(config: StereoNetConfig, schedule: TrainSchedule, loss_fn: LossFn, *, frames: str, depth_gt: str,
                 masks_gt: str, classes: list[str], validation: StereoValidation, crop: tuple[int, int],
                 swap_flip: bool, device: str, shared_epochs: int, checkpoint_dir: Path, log_dir: Path,
                 model_path: Path, run_key: Mapping[str, Any], meta: Mapping[str, Any],
                 init_checkpoint: str | None = None, sync_split_decoders: bool = False) -> None:  # fmt: skip
    """Train the network ``config`` on the train split of the stores (``frames``, ``depth_gt``'s
    completed depth, ``masks_gt``'s masks of ``classes``) and write it to ``model_path``.

    ``schedule`` holds the whole run's ``epochs`` and ``seed``; with ``shared_epochs`` > 0 (a split
    ``config`` only) the first of them train one decoder, the rest the split model started from it
    (seed stream :data:`STREAM_SPLIT_PHASE`). Samples are cropped to ``crop`` (H, W) px, swapped and
    flipped when ``swap_flip``; ``validation`` runs after every epoch, logged under :data:`VAL_PREFIX`
    to ``log_dir`` (dvclive) with one progress line per epoch on stderr. ``init_checkpoint``: published
    HD3 weights to start from; ``sync_split_decoders``: both decoder chains start equal. Checkpoints go
    to ``checkpoint_dir`` (removed when done); a resumed run must have the same ``run_key`` (the frame
    ids of the train split are added to it). The model file's meta is ``meta`` plus ``steps``,
    ``shared_epochs`` and the per-epoch ``history``. Under torchrun both phases run in one process
    group, and rank 0 alone logs, reports and writes.
    """
    split_epochs = schedule.epochs - shared_epochs
    if not 0 <= shared_epochs < schedule.epochs or (shared_epochs and not config.split):
        raise ValueError(f"shared_epochs must be in 0..{schedule.epochs - 1} and 0 for a single-decoder network, "
                         f"got {shared_epochs} (split={config.split})")  # fmt: skip
    seed = schedule.seed
    seed_everything(seed)
    # with shared epochs, phase 1 trains this single-decoder model and phase 2 the split one from it
    model = HD3Stereo(dataclasses.replace(config, split=False) if shared_epochs else config)
    if init_checkpoint:
        load_hd3_checkpoint(model, read_hd3_checkpoint(init_checkpoint))
    if sync_split_decoders:
        model.sync_split_decoders()
    train_set = StereoFrameSet(frames, depth_gt, masks_gt, "train", classes)
    n_val = len(StereoFrameSet(frames, depth_gt, masks_gt, "val", classes))
    val_set = StereoFrameSet(frames, depth_gt, masks_gt, "val", classes,
                             indices=list(range(min(validation.frames, n_val))))  # fmt: skip
    ckpt_dir = Path(checkpoint_dir)
    key = {**run_key, "train_frames": StoreReader(frames, FRAMES).split("train").frame_ids}
    main = is_main_process()

    def run_phase(net: HD3Stereo, epochs: int, phase: str, phase_seed: int, ckpt: Path, offset: tuple[int, int],
                  log: bool = True) -> Any:  # fmt: skip
        return fit(
            net, train_set, loss_fn, dataclasses.replace(schedule, epochs=epochs, seed=phase_seed), ckpt,
            logger=MetricLogger(log_dir, step_offset=offset[0], epoch_offset=offset[1]) if main and log else None,
            val_fn=make_validation(val_set, validation.far_depth, validation.level_frames, None,
                                   validation.d1_abs_px, validation.d1_rel),
            augment=partial(augment_sample, crop=(crop[0], crop[1]), swap_flip=swap_flip),
            device=device, run_key={**key, "phase": phase},
            restart_on_mismatch=True, val_prefix=VAL_PREFIX, report=partial(EpochReporter, label=phase),
        )  # fmt: skip

    history: list[dict[str, Any]] = []
    steps = 0
    with distributed_context(device):  # both phases in one process group under torchrun
        if shared_epochs:
            # once the split phase has a checkpoint the shared one is complete: restoring it must not cut
            # the split phase's rows from the log
            split_started = (ckpt_dir / "split" / CHECKPOINT_NAME).exists()
            first = run_phase(model, shared_epochs, "shared", seed, ckpt_dir / "shared", (0, 0), log=not split_started)
            model = HD3Stereo(config)
            model.load_shared_decoder(first.model)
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
        save_stereo_model(model_path, result.model, config,
                          {**meta, "steps": steps, "shared_epochs": shared_epochs, "history": history})  # fmt: skip
        shutil.rmtree(ckpt_dir, ignore_errors=True)
