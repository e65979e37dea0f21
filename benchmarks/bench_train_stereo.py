"""How long will ``train_stereo`` take here? Times one epoch of each phase on this machine's stores and
projects the configured schedule.

    python benchmarks/bench_train_stereo.py                     # after dvc repro (needs the stores)
    python benchmarks/bench_train_stereo.py --threads 1 2 --group car

Runs the stage's own training code (``stages.train_stereo.train``) twice per thread count on the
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

from pipeline.store import FRAMES, StoreReader
from stages.config import PathsConfig, ProfileConfig, load_section, read_params
from stages.train_stereo import train


def time_epoch(params: dict[str, Any], group: str, split: bool, work: Path) -> float:
    """Wall seconds of one training epoch (validation included) of the split or single network."""
    p = copy.deepcopy(params)
    p["stereo"]["model"]["split"] = split
    p["profile"]["stereo"].update({"epochs": 1, "shared_epochs": 0, "nproc": 1})
    tag = "split" if split else "single"
    for key in ("stereo_models", "checkpoints_dir", "logs_dir"):
        p["paths"][key] = str(work / tag / key)
    start = time.perf_counter()
    train(group, p)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--group", default="car")
    ap.add_argument("--threads", type=int, nargs="+", default=[torch.get_num_threads()])
    args = ap.parse_args()
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    tcfg = load_section(params, "profile", ProfileConfig).stereo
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
