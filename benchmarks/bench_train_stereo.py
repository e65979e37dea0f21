"""How long will ``train_stereo`` take here? Times one epoch of each phase on this machine's stores and
projects the configured schedule.

    python benchmarks/bench_train_stereo.py                     # after dvc repro (needs the stores)
    python benchmarks/bench_train_stereo.py --threads 1 2 --group car

Runs the library's training run (:func:`pipeline.stereo.training.train_stereo`, built from the params
as stage ``train_stereo`` builds it: :mod:`pipeline.stereo.config`) twice per thread count on the
current params: one epoch of the single-decoder network (what a split model trains during its
``profile.stereo.shared_epochs``) and one epoch of the split network, each with its per-epoch
validation. Weights, checkpoints and logs go to a temporary folder, so nothing under ``data/`` is
touched. Prints seconds per step of each phase and the projected minutes of the whole schedule
(``shared_epochs`` epochs of the first, the rest of the second; a single-decoder ``stereo`` group trains
every epoch in the first phase).
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from pipeline.stereo.config import StereoConfig, StereoTrainConfig
from pipeline.stereo.training import StereoValidation, train_stereo
from pipeline.store import FRAMES, StoreReader
from stages.config import PathsConfig, StereoEvalConfig, load_section, read_class_group, read_params


def time_epoch(params: dict[str, Any], group: str, split: bool, work: Path) -> float:
    """Wall seconds of one training epoch (validation included) of the split or single network."""
    p = copy.deepcopy(params)
    p["stereo"]["model"]["split"] = split
    p["profile"]["stereo"].update({"epochs": 1, "shared_epochs": 0, "nproc": 1})
    paths = load_section(p, "paths", PathsConfig)
    tcfg = load_section(p, "profile.stereo", StereoTrainConfig)
    stereo = load_section(p, "stereo", StereoConfig)
    ev = load_section(p, "stereo_eval", StereoEvalConfig)
    tag = work / ("split" if split else "single")
    start = time.perf_counter()
    train_stereo(stereo.net_config(tcfg), tcfg.schedule(int(p["seed"])), stereo.loss_function(tcfg),
                 frames=paths.frames, depth_gt=paths.depth_gt, masks_gt=paths.masks_gt,
                 classes=read_class_group(p, group),
                 validation=StereoValidation(frames=tcfg.val_frames, far_depth=ev.far_depth, d1_abs_px=ev.d1_abs_px,
                                             d1_rel=ev.d1_rel, level_frames=tcfg.level_diagnostic_frames),
                 crop=(tcfg.crop[0], tcfg.crop[1]), swap_flip=tcfg.swap_flip, device=tcfg.device, shared_epochs=0,
                 checkpoint_dir=tag / "checkpoints", log_dir=tag / "logs", model_path=tag / f"{group}.pt",
                 run_key={"benchmark": tag.name}, meta={"group": group},
                 init_checkpoint=stereo.init_checkpoint, sync_split_decoders=stereo.sync_split_decoders)  # fmt: skip
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--group", default="car")
    ap.add_argument("--threads", type=int, nargs="+", default=[torch.get_num_threads()])
    args = ap.parse_args()
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    tcfg = load_section(params, "profile.stereo", StereoTrainConfig)
    n_train = len(StoreReader(paths.frames, FRAMES).split("train"))
    steps = n_train // tcfg.batch_size
    split_model = bool(params["stereo"]["model"]["split"])
    shared = tcfg.shared_epochs if split_model else tcfg.epochs
    rest = tcfg.epochs - shared
    print(
        f"{args.group}: {n_train} train frames, {steps} steps per epoch, batch {tcfg.batch_size}, crop "
        f"{tcfg.crop[0]}x{tcfg.crop[1]}; schedule {shared} single-decoder + {rest} split epochs"
    )
    for threads in args.threads:
        torch.set_num_threads(threads)
        with tempfile.TemporaryDirectory() as tmp:
            single = time_epoch(params, args.group, False, Path(tmp))
            split = time_epoch(params, args.group, True, Path(tmp)) if rest else 0.0
        total = shared * single + rest * split
        print(
            f"threads {threads}: single-decoder epoch {single:.1f} s ({single / steps:.3f} s/step), split epoch "
            f"{split:.1f} s ({split / steps:.3f} s/step); projected train_stereo {total / 60:.1f} min"
        )


if __name__ == "__main__":
    main()
