"""Stage train_stereo@<group>: train the (split) HD3 stereo network for one class group.

    python -m stages.train_stereo --group car      # reads params.yaml: stereo, profile.stereo, seed

Writes ``paths.stereo_models``/<group>.pt and dvclive logs under ``paths.logs_dir``/stereo_<group>.
Checkpoints go to ``paths.checkpoints_dir``/stereo_<group>: a killed run restarted with the same
params resumes there; a finished run removes them. With ``profile.stereo.nproc`` > 1 the stage
re-launches itself under torchrun (DistributedDataParallel).
"""

from __future__ import annotations

import shutil
from functools import partial
from pathlib import Path
from typing import Any

import torch

from pipeline.eval.stereo import StereoEvaluator
from pipeline.geometry.frames import disparity_to_depth, focal_length, stereo_baseline
from pipeline.stereo import HD3Stereo, StereoNetConfig, load_hd3_checkpoint, read_hd3_checkpoint, stereo_loss
from pipeline.stereo.inference import predict_disparity
from pipeline.stereo.persist import save_stereo_model
from pipeline.stereo.training_data import StereoFrameSet, augment_sample
from pipeline.train import MetricLogger, TrainSchedule, fit, is_main_process, run_maybe_distributed, seed_everything
from stages.config import (
    PathsConfig,
    ProfileConfig,
    StereoConfig,
    load_section,
    read_params,
    stage_parser,
)


def net_config(stereo: StereoConfig, profile: ProfileConfig) -> StereoNetConfig:
    """The network: structure from the stereo group, size from the profile."""
    return StereoNetConfig(
        width=profile.stereo.width, split=stereo.model.split, corr_range=tuple(stereo.model.corr_range),
        tree_levels=tuple(profile.stereo.tree_levels), decoder_channels=profile.stereo.decoder_channels,
        confidence=stereo.model.confidence,  # type: ignore[arg-type]
        fuse_embeddings=stereo.model.fuse_embeddings,
    )  # fmt: skip


def make_loss(stereo: StereoConfig) -> Any:
    loss_cfg = stereo.loss

    def loss_fn(model: torch.nn.Module, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        out = model(batch["left"], batch["right"], batch["fg"])
        valid = batch["disparity"] > 0
        lam = loss_cfg.lambda_fg
        if lam is None:  # uniform over valid pixels: weight the two terms by their pixel shares
            lam = float((batch["fg"] * valid).sum() / valid.sum().clamp(min=1))
        return stereo_loss(out, batch["disparity"], batch["fg"], lambda_fg=lam, alpha=loss_cfg.alpha,
                           focal_u=batch["focal_u"], baseline=batch["baseline"], P2=batch["P2"],
                           level_weights=loss_cfg.level_weights, pc_beta=loss_cfg.pc_beta,
                           decomposition=loss_cfg.decomposition)  # type: ignore[arg-type]  # fmt: skip

    return loss_fn


def make_validation(val: StereoFrameSet, far_depth: float, device: str) -> Any:
    def val_fn(model: torch.nn.Module, epoch: int) -> dict[str, float]:
        ev = StereoEvaluator(far_depth=far_depth)
        for i in range(len(val)):
            s = val[i]
            disp, conf, _ = predict_disparity(model, s["left"], s["right"], s["fg"], device)  # type: ignore[arg-type]
            fu, b = focal_length(s["calib"])[0], stereo_baseline(s["calib"])
            gt_depth = disparity_to_depth(s["disparity"], fu, b)  # the completed GT, as disparity was made
            ev.add(disp, conf, gt_depth, s["fg"], fu, b)
        r = ev.result()
        return {"epe": r["epe"], "d1": r["d1"], "absrel_fg": r["absrel"]["fg"], "absrel_fg_far": r["absrel"]["fg_far"]}

    return val_fn


def train(group: str, params: dict[str, Any]) -> None:
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    stereo = load_section(params, "stereo", StereoConfig)
    if group not in params["class_groups"]:
        raise ValueError(f"class group {group!r} is not in params class_groups {sorted(params['class_groups'])}")
    classes = list(params["class_groups"][group])
    seed = int(params["seed"])
    tcfg = profile.stereo
    seed_everything(seed)
    config = net_config(stereo, profile)
    model = HD3Stereo(config)
    if stereo.init_checkpoint:
        load_hd3_checkpoint(model, read_hd3_checkpoint(stereo.init_checkpoint))
    train_set = StereoFrameSet(paths.frames, paths.depth_gt, paths.masks_gt, "train", classes)
    n_val = len(StereoFrameSet(paths.frames, paths.depth_gt, paths.masks_gt, "val", classes))
    val_set = StereoFrameSet(paths.frames, paths.depth_gt, paths.masks_gt, "val", classes,
                             indices=list(range(min(tcfg.val_frames, n_val))))  # fmt: skip
    schedule = TrainSchedule(
        epochs=tcfg.epochs, batch_size=tcfg.batch_size, lr=tcfg.lr, milestones=tuple(tcfg.milestones),
        gamma=tcfg.gamma, checkpoint_every=tcfg.checkpoint_every, log_every=tcfg.log_every,
        num_workers=tcfg.num_workers, seed=seed, grad_clip=tcfg.grad_clip, ema_decay=tcfg.ema_decay,
        drop_last=True,
    )  # fmt: skip
    ckpt_dir = Path(paths.checkpoints_dir) / f"stereo_{group}"
    run_key = {"group": group, "classes": classes, "stereo": params["stereo"], "profile": params["profile"]["stereo"],
               "data": params["data"]}  # fmt: skip
    result = fit(
        model, train_set, make_loss(stereo), schedule, ckpt_dir,
        logger=MetricLogger(Path(paths.logs_dir) / f"stereo_{group}") if is_main_process() else None,
        val_fn=make_validation(val_set, float(params["stereo_eval"]["far_depth"]), tcfg.device),
        augment=partial(augment_sample, crop=tuple(tcfg.crop), swap_flip=tcfg.swap_flip),
        device=tcfg.device, run_key=run_key, restart_on_mismatch=True,
    )  # fmt: skip
    if is_main_process():
        save_stereo_model(Path(paths.stereo_models) / f"{group}.pt", result.model, config,  # type: ignore[arg-type]
                          {"group": group, "classes": classes, "steps": result.step, "history": result.history})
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
