"""Which decoder of the split network fails where? The diagnostic behind "far cars lose to SGBM".

    python benchmarks/diag_stereo_decoders.py                      # after dvc repro: the car model on val
    python benchmarks/diag_stereo_decoders.py --model M.pt --every 2 --bands 0 10 20 40

Runs the trained split stereo model (``paths.stereo_models``/<group>.pt) on every ``--every``-th val
frame three times: with the test-time masks (``masks.store``, what ``infer_stereo`` does), with an
all-foreground mask (the foreground decoder alone, everywhere) and with an all-background mask (the
background decoder alone), and runs OpenCV's StereoSGBM (``stereo_eval.sgbm``, rows filled). On the
class group's GT-mask pixels with sparse LiDAR GT (``paths.depth_gt``, disparity f_u b / z as ``stereo.json``), per band of GT depth (m), it
prints the number of pixels, the median signed disparity error (prediction - GT, px; positive = too
near) and the mean absolute error (EPE, px) of each. A second table splits the pipeline's output by
whether the test-time mask holds the pixel (decoded by the foreground decoder) or misses it
(background decoder), and by the distance to the GT mask's edge (<= ``--edge`` px: boundary pixels,
where the stride-4 output blends object and background).

On a single-decoder model the three runs coincide (the mask is ignored).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import cv2
import numpy as np
import torch

from pipeline.eval.stereo_baselines import SgbmSettings, sgbm_disparity
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import depth_to_disparity, focal_length, stereo_baseline
from pipeline.masks.gt import foreground_mask
from pipeline.stereo.inference import predict_disparity
from pipeline.stereo.persist import load_stereo_model
from pipeline.store import DEPTH_GT, FRAMES, MASKS, StoreReader
from stages.config import MasksConfig, PathsConfig, StereoEvalConfig, load_section, read_params


def edge_distance(instance: np.ndarray) -> np.ndarray:
    """(H, W) uint16 instance ids -> (H, W) float32 distance (px) of each pixel to the nearest pixel
    whose 4-neighbour has another id (background included)."""
    edge = np.zeros(instance.shape, bool)
    dx = instance[:, 1:] != instance[:, :-1]
    dy = instance[1:] != instance[:-1]
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:] |= dy
    edge[:-1] |= dy
    return cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, 3)


def row(label: str, e: np.ndarray) -> str:
    if len(e) == 0:
        return f"{label:>28} {0:8d} {'-':>7} {'-':>6}"
    return f"{label:>28} {len(e):8d} {np.median(e):+7.2f} {np.mean(np.abs(e)):6.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--group", default="car")
    ap.add_argument("--model", help="stereo model file (default: paths.stereo_models/<group>.pt)")
    ap.add_argument("--every", type=int, default=4, help="use every k-th val frame")
    ap.add_argument("--bands", type=float, nargs="+", default=[0.0, 10.0, 20.0, 40.0], help="band edges, m")
    ap.add_argument("--edge", type=float, default=2.0, help="boundary pixels: at most this far from the GT mask edge")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    masks_cfg = load_section(params, "masks", MasksConfig)
    ev = load_section(params, "stereo_eval", StereoEvalConfig)
    sgbm = SgbmSettings(**dataclasses.asdict(ev.sgbm))
    classes = [str(c) for c in params["class_groups"][args.group]]
    model, _ = load_stereo_model(args.model or Path(paths.stereo_models) / f"{args.group}.pt")
    frames = StoreReader(paths.frames, FRAMES).split("val")
    gt = StoreReader(paths.depth_gt, DEPTH_GT).split("val")
    gt_masks = StoreReader(paths.masks_gt, MASKS).split("val")
    test_masks = StoreReader(masks_cfg.store, MASKS).split("val")
    for path, reader in ((paths.depth_gt, gt), (paths.masks_gt, gt_masks), (masks_cfg.store, test_masks)):
        if reader.frame_ids != frames.frame_ids:
            raise SystemExit(f"{path}: its val frames differ from {paths.frames}'s; re-run dvc repro")
    runs = ("pipeline", "fg decoder alone", "bg decoder alone", "SGBM")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in (*runs, "depth", "in_mask", "edge")}
    for i in range(0, len(frames), args.every):
        left, right = frames.map("left", i), frames.map("right", i)
        fg = foreground_mask(gt_masks.map("instance", i), gt_masks.ragged("instances", i, "type"), classes)
        depth = gt.map("sparse", i)
        calib = Calibration.from_array(frames.frame("calib", i))
        d_gt = depth_to_disparity(depth.astype(np.float64), focal_length(calib)[0], stereo_baseline(calib))
        sel = fg & (depth > 0)
        if not sel.any():
            continue
        test_fg = foreground_mask(test_masks.map("instance", i), test_masks.ragged("instances", i, "type"), classes)
        preds = {
            "pipeline": predict_disparity(model, left, right, test_fg)[0],
            "fg decoder alone": predict_disparity(model, left, right, np.ones_like(test_fg))[0],
            "bg decoder alone": predict_disparity(model, left, right, np.zeros_like(test_fg))[0],
            "SGBM": sgbm_disparity(left, right, sgbm)[0],
        }
        for name, pred in preds.items():
            cols[name].append(pred[sel] - d_gt[sel])
        cols["depth"].append(depth[sel])
        cols["in_mask"].append(test_fg[sel].astype(np.float32))
        cols["edge"].append(edge_distance(gt_masks.map("instance", i))[sel])
    data = {k: np.concatenate(v) if v else np.zeros(0, np.float32) for k, v in cols.items()}
    z = data["depth"]
    print(f"{args.group}: {len(range(0, len(frames), args.every))} val frames, {len(z)} GT-mask pixels with "
          f"LiDAR GT; test-time masks {masks_cfg.name}")  # fmt: skip
    print(f"{'depth band / predictor':>28} {'n':>8} {'median':>7} {'EPE':>6}")
    edges = [*args.bands, np.inf]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        band = (z >= lo) & (z < hi)
        print(f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f">= {lo:g} m")
        for name in runs:
            print(row(name, data[name][band]))
    print(f"\nthe pipeline's output by test-time mask and by distance to the GT mask edge (<= {args.edge:g} px)")
    in_mask, near_edge = data["in_mask"] > 0.5, data["edge"] <= args.edge
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        band = (z >= lo) & (z < hi)
        print(f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f">= {lo:g} m")
        for label, s in (("in the test-time mask", in_mask), ("missed by it", ~in_mask),
                         ("boundary", near_edge), ("interior", ~near_edge)):  # fmt: skip
            print(row(label, data["pipeline"][band & s]))
            if label in ("boundary", "interior"):
                print(row(f"  SGBM, {label}", data["SGBM"][band & s]))


if __name__ == "__main__":
    main()
