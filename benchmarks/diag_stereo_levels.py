"""Which pyramid levels fail at which disparities? The diagnostic behind "near objects fail".

    python benchmarks/diag_stereo_levels.py                      # after dvc repro: the car model on val
    python benchmarks/diag_stereo_levels.py --model M.pt --every 5 --bands 0 20 40

Runs the trained stereo model (``paths.stereo_models``/<group>.pt) on every ``--every``-th frame of
``--split`` (val; ``--split train`` asks whether the network fits the frames it was trained on)
with the GT masks, and prints per band of GT disparity (full-resolution px, at the sparse LiDAR pixels
of ``paths.depth_gt``) and per decoded pyramid level (coarse to fine, then the output): the number of
pixels, the median signed error (prediction - GT; negative = too far) and the mean absolute error, for
all pixels and for the class group's foreground pixels. A level whose error does not shrink on the
level before it adds nothing; a band whose coarsest level is already far off cannot be recovered by
levels whose search range is smaller than that error. It also prints the share of pixels whose match
would lie left of the right image (x < d): no method can match those.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from pipeline.stereo.inference import predict_disparity
from pipeline.stereo.model import level_stride
from pipeline.stereo.persist import load_stereo_model
from pipeline.store import DEPTH_GT, FRAMES, MASKS, StoreReader
from stages.config import PathsConfig, load_section, read_params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--group", default="car")
    ap.add_argument("--model", help="stereo model file (default: paths.stereo_models/<group>.pt)")
    ap.add_argument("--every", type=int, default=5, help="use every k-th frame of the split")
    ap.add_argument("--split", default="val", help="the split whose frames are run (val, train)")
    ap.add_argument("--bands", type=float, nargs="+", default=[0.0, 20.0, 40.0], help="band edges, px")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    classes = {str(c) for c in params["class_groups"][args.group]}
    model, _ = load_stereo_model(args.model or Path(paths.stereo_models) / f"{args.group}.pt")
    frames = StoreReader(paths.frames, FRAMES).split(args.split)
    gt = StoreReader(paths.depth_gt, DEPTH_GT).split(args.split)
    masks_store = StoreReader(paths.masks_gt, MASKS)
    mask_classes = [str(c) for c in masks_store.attrs["classes"]]  # type: ignore[union-attr]
    masks = masks_store.split(args.split)
    edges = [*args.bands, np.inf]
    errors: dict[tuple[str, int, bool], list[np.ndarray]] = {}
    unmatchable = [0, 0]
    for i in range(0, len(frames), args.every):
        inst = masks.map("instance", i)
        types = masks.ragged("instances", i, "type")
        keep = np.array([0] + [1 if mask_classes[int(t)] in classes else 0 for t in types], bool)
        fg = keep[inst]
        disp, _, _, levels = predict_disparity(model, frames.map("left", i), frames.map("right", i), fg,
                                               return_levels=True)  # fmt: skip
        d_gt = gt.map("disparity", i)
        valid = (gt.map("sparse", i) > 0) & (d_gt > 0)
        x = np.broadcast_to(np.arange(d_gt.shape[1])[None], d_gt.shape)
        unmatchable[0] += int((valid & (x < d_gt)).sum())
        unmatchable[1] += int(valid.sum())
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            band = valid & (d_gt >= lo) & (d_gt < hi)
            name = f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">={lo:g}"
            for lvl, pred in enumerate([*levels, disp]):
                for is_fg in (False, True):
                    sel = band & fg if is_fg else band
                    errors.setdefault((name, lvl, is_fg), []).append(pred[sel] - d_gt[sel])
    n_levels = len(levels)
    print(f"{args.group}: {len(range(0, len(frames), args.every))} {args.split} frames; level strides "
          f"{[level_stride(model.config.first_level + k) for k in range(n_levels)]}; last row = the output")  # fmt: skip
    print(f"pixels whose match lies left of the right image: {unmatchable[0] / max(unmatchable[1], 1):.1%}")
    print(f"{'GT band px':>10} {'level':>5} | {'all: n':>8} {'median':>7} {'EPE':>6} | {'fg: n':>8} {'median':>7} {'EPE':>6}")
    for name in dict.fromkeys(k[0] for k in errors):
        for lvl in range(n_levels + 1):
            cells = []
            for is_fg in (False, True):
                e = np.concatenate(errors[(name, lvl, is_fg)])
                cells.append(f"{len(e):8d} {np.median(e):7.2f} {np.mean(np.abs(e)):6.2f}" if len(e) else
                             f"{0:8d} {'-':>7} {'-':>6}")  # fmt: skip
            label = "out" if lvl == n_levels else str(lvl)
            print(f"{name:>10} {label:>5} | {cells[0]} | {cells[1]}")


if __name__ == "__main__":
    main()
