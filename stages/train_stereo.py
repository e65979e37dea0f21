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

from pipeline.stereo.config import StereoConfig, StereoTrainConfig
from pipeline.stereo.training import StereoValidation, train_stereo
from pipeline.train import run_maybe_distributed
from stages.config import (
    ParamsError,
    PathsConfig,
    StereoEvalConfig,
    load_section,
    read_class_group,
    read_params,
    read_seed,
    stage_parser,
)


def train(group: str, params: dict[str, Any]) -> None:
    paths = load_section(params, "paths", PathsConfig)
    tcfg = load_section(params, "profile.stereo", StereoTrainConfig)
    stereo = load_section(params, "stereo", StereoConfig)
    ev = load_section(params, "stereo_eval", StereoEvalConfig)
    classes = read_class_group(params, group)
    seed = read_seed(params)
    try:
        shared_epochs, _ = stereo.phase_epochs(tcfg)
    except ValueError as err:
        raise ParamsError(str(err)) from None
    train_stereo(
        stereo.net_config(tcfg), tcfg.schedule(seed), stereo.loss_function(tcfg),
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
    nproc = load_section(params, "profile.stereo", StereoTrainConfig).nproc
    return run_maybe_distributed(nproc, lambda: train(args.group, params))


if __name__ == "__main__":
    raise SystemExit(main())
