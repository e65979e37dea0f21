"""Does the RCNN improve on the RPN's proposals? The diagnostic behind "which half of PointRCNN loses the
boxes".

    python benchmarks/diag_detector_refine.py --group car --split val --frames 40   # after dvc repro

Loads the trained detector of ``--group`` (``paths.detector_models``) and its clouds (``paths.clouds_dir``),
samples each frame's input as ``detect`` does (seeded per frame), and for every RoI (the RPN's test-time
proposals after NMS) matches the GT box it overlaps most (3D IoU, all difficulties). It prints, over the
RoIs that reach a GT box at IoU >= 0.1 / 0.3 / 0.5 / 0.7:

* the mean 3D IoU of the proposal and of the RCNN's refined box with that GT box, the share of RoIs the
  refinement improves, and the share at IoU >= 0.7 before and after;
* the median and spread of the box error (refined minus GT: h, w, l, x, y, z in metres; ry in radians,
  folded by a half turn, which leaves the IoU unchanged);
* how well each score ranks the boxes it scores: Spearman between the RPN score and the proposal's IoU,
  and between the RCNN score and the refined box's IoU (over every RoI, matched or not), since KITTI's AP
  ranks detections by score.

A refinement that lowers the IoU, or a score that ranks worse than the RPN's, points at the RCNN; errors
with a median far from 0 point at a coding or convention bug; a wide spread with a median near 0 at a
network short of training. ``--split train`` runs the same on frames the detector was trained on (no
augmentation): much better there than on val is overfitting, the same is a model short of steps.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from pipeline.detector.coder import decode
from pipeline.detector.config import DetectorConfig
from pipeline.detector.data import CloudSet, EmptyScopeError, prepare_input
from pipeline.detector.model import load_detector, point_extras, pool_rois, rpn_proposals
from pipeline.detector.roi import from_canonical_boxes
from pipeline.detector.run import STREAM_DETECT
from pipeline.geometry.boxes import wrap_angle
from pipeline.geometry.iou import box3d_overlap
from pipeline.train.seeding import derive_seed
from stages.config import PathsConfig, load_section, read_class_group, read_params, read_seed

BOX_FIELDS = ("h", "w", "l", "x", "y", "z", "ry")


def roi_rows(model: torch.nn.Module, data: CloudSet, frames: list[int], det: DetectorConfig, seed: int) -> np.ndarray:
    """One row per RoI: [proposal IoU, refined IoU, RPN score, RCNN score, matched (0/1), refined - GT (7)]."""
    cfg = model.cfg
    props_cfg = det.test_proposals
    means = torch.tensor(cfg.mean_sizes, dtype=torch.float32)
    rows = []
    for i in frames:
        s = data[i]
        rng = np.random.default_rng(derive_seed(seed, STREAM_DETECT, i))
        try:
            raw, inp = prepare_input(s["points"], cfg.num_points, cfg.use_confidence, rng, det.point_sampling())
        except EmptyScopeError:  # no point in the area scope
            continue
        points, raw_t = torch.from_numpy(inp[None]), torch.from_numpy(raw[None])
        with torch.no_grad():
            out, props = rpn_proposals(model.rpn, points, props_cfg)
            p = props[0]
            rois = p["boxes"].float()
            if len(rois) == 0:
                continue
            seg = torch.sigmoid(out["cls"][0]).max(dim=1).values
            pts, feats, empty = pool_rois(raw_t[0], point_extras(raw_t[0], seg, cfg), out["features"][0], rois, cfg)
            pred = model.rcnn(pts, feats)
            score = torch.sigmoid(pred["cls"].gather(1, p["cls"][:, None]).squeeze(1))
            score = torch.where(empty, torch.zeros_like(score), score)
            can = decode(pred["reg"], torch.zeros(len(rois), 3), means[p["cls"]], model.rcnn.layout)
            refined = from_canonical_boxes(can, rois).numpy().astype(np.float64)
        gt = s["boxes"]
        r = rois.numpy().astype(np.float64)
        if len(gt) == 0:
            iou0 = iou1 = np.zeros(len(r))
            err = np.full((len(r), 7), np.nan)
            matched = np.zeros(len(r))
        else:
            before, after = box3d_overlap(r, gt), box3d_overlap(refined, gt)
            j = before.argmax(axis=1)
            k = np.arange(len(r))
            iou0, iou1 = before[k, j], after[k, j]
            err = refined - gt[j]
            err[:, 6] = wrap_angle(2 * err[:, 6]) / 2  # a half turn leaves the box (and its IoU) unchanged
            matched = np.ones(len(r))
        rows.append(np.column_stack([iou0, iou1, p["scores"].numpy(), score.numpy(), matched, err]))
    return np.concatenate(rows) if rows else np.zeros((0, 12))


def report(rows: np.ndarray) -> str:
    lines = [f"{len(rows)} RoIs, {int(rows[:, 4].sum())} in frames with GT"]
    for lo in (0.1, 0.3, 0.5, 0.7):
        m = rows[:, 0] >= lo
        if not m.any():
            continue
        b, a = rows[m, 0], rows[m, 1]
        lines.append(
            f"  proposal IoU >= {lo}: {m.sum():4d} RoIs, mean IoU {b.mean():.3f} -> refined {a.mean():.3f}, "
            f"improved {(a > b).mean():.2f}, IoU >= 0.7 {(b >= 0.7).mean():.2f} -> {(a >= 0.7).mean():.2f}"
        )
    m = rows[:, 0] >= 0.3
    if m.any():
        err = rows[m, 5:]
        parts = ", ".join(f"{n} {np.median(err[:, c]):+.3f} ({np.percentile(err[:, c], 25):+.2f}..{np.percentile(err[:, c], 75):+.2f})"
                          for c, n in enumerate(BOX_FIELDS))  # fmt: skip
        lines.append(f"  refined - GT at proposal IoU >= 0.3, median (quartiles): {parts}")
    if len(rows) > 2:
        rpn = spearmanr(rows[:, 2], rows[:, 0]).correlation
        rcnn = spearmanr(rows[:, 3], rows[:, 1]).correlation
        lines.append(f"  Spearman: RPN score vs proposal IoU {rpn:.2f}; RCNN score vs refined IoU {rcnn:.2f}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--group", default="car")
    ap.add_argument("--split", default="val")
    ap.add_argument("--frames", type=int, default=40, help="the first N frames of the split")
    args = ap.parse_args()
    torch.set_num_threads(1)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    det = load_section(params, "detector", DetectorConfig)
    classes = tuple(read_class_group(params, args.group))
    model, _ = load_detector(Path(paths.detector_models) / f"{args.group}.pt")
    data = CloudSet(Path(paths.clouds_dir) / f"{args.group}.zarr", paths.frames, args.split, classes, train=False)
    t0 = time.perf_counter()
    rows = roi_rows(model, data, list(range(min(args.frames, len(data)))), det, read_seed(params))
    print(f"{args.group} / {args.split}, {min(args.frames, len(data))} frames ({time.perf_counter() - t0:.0f} s):")
    print(report(rows))


if __name__ == "__main__":
    main()
