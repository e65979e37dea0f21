"""Can the RPN fit a handful of frames? The diagnostic behind "is the detector broken or undertrained".

    python benchmarks/diag_detector_fit.py --frames 8 --steps 600 --lr 1e-3   # after dvc repro (frames store)

Writes whole-scan LiDAR clouds of the train and val splits (:mod:`pipeline.detector.lidar_clouds`) to a
temporary folder, trains the RPN of the current params (``profile.detector``, ``detector``) on the first
``--frames`` train frames with GT boxes (input sampling only, no other augmentation, Adam at a constant LR,
gradient clipping 1.0, one thread), and prints the loss every 25 steps, then on those frames and on 20 val
frames: the GT recall at 3D IoU 0.5 / 0.7 by the RPN's test-time proposals, the foreground segmentation
precision / recall at the seg threshold, the x / z / heading bin accuracy of GT foreground points and the
3D IoU of the boxes they decode to. A detector that cannot fit 8 frames has a bug; one that fits them
as slowly as it learns val is short of steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.detector.coder import decode, encode
from pipeline.detector.config import DetectorConfig, DetectorNetConfig, DetectorTrainConfig, TargetConfig
from pipeline.detector.data import CloudSet, prepare_input
from pipeline.detector.diagnostics import RecallCounter
from pipeline.detector.lidar_clouds import write_lidar_clouds
from pipeline.detector.model import PointRCNN, collate, rpn_layout, rpn_loss, rpn_proposals
from pipeline.detector.targets import rpn_point_labels
from pipeline.geometry.iou import box3d_overlap_pairs
from stages.config import PathsConfig, load_section, read_params


def report(rpn: Any, ds: CloudSet, ids: list[int], cfg: Any, det: DetectorConfig, rng: np.random.Generator) -> str:
    rpn.eval()
    recall = RecallCounter()
    lay = rpn_layout(cfg)
    means = torch.tensor(cfg.mean_sizes, dtype=torch.float32)
    tp = fp = fn = 0
    hits: dict[str, list[np.ndarray]] = {"x_bin": [], "z_bin": [], "ry_bin": []}
    ious = []
    for i in ids:
        s = ds[i]
        raw, inp = prepare_input(s["points"], cfg.num_points, cfg.use_confidence, rng, det.point_sampling())
        batch = collate([{"input": inp, "raw": raw, "boxes": s["boxes"], "box_class": s["box_class"]}])
        out, props = rpn_proposals(rpn, batch["points"], det.test_proposals)
        recall.add(s["boxes"], props[0]["boxes"].numpy())
        _, weight, index = rpn_point_labels(inp[:, :3], s["boxes"], s["box_class"], len(cfg.classes))
        pos = torch.sigmoid(out["cls"][0]).max(dim=1).values.numpy() > cfg.seg_threshold
        gt = index >= 0
        tp, fp, fn = tp + int((pos & gt).sum()), fp + int((pos & ~gt & (weight > 0)).sum()), fn + int((~pos & gt).sum())
        fg = np.flatnonzero(gt)
        if len(fg) == 0:
            continue
        boxes = torch.from_numpy(s["boxes"][index[fg]]).float()
        ref = torch.from_numpy(inp[fg, :3])
        m = means[torch.from_numpy(s["box_class"][index[fg]])]
        target = encode(boxes, ref, m, lay)
        reg = out["reg"][0, torch.from_numpy(fg)]
        sl = lay.slices()
        for k in hits:
            hits[k].append((reg[:, sl[k]].argmax(dim=1) == target[k]).numpy())
        dec = decode(reg, ref, m, lay).numpy().astype(np.float64)
        ar = np.arange(len(fg))
        ious.append(box3d_overlap_pairs(dec, boxes.numpy().astype(np.float64), ar, ar))
    rpn.train()
    r = recall.result()
    iou = np.concatenate(ious) if ious else np.zeros(0)
    acc = " ".join(f"{k} {np.concatenate(v).mean():.2f}" for k, v in hits.items() if v)
    return (f"{r['gt']} GT: proposal recall@0.5 {r['recall_0.5']:.3f} @0.7 {r['recall_0.7']:.3f}; seg P/R "
            f"{tp / max(1, tp + fp):.2f}/{tp / max(1, tp + fn):.2f}; fg-point bin accuracy {acc}; decoded-box IoU "
            f"mean {iou.mean() if len(iou) else float('nan'):.2f}, >=0.7 {(iou >= 0.7).mean() if len(iou) else 0:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--num-points", type=int, default=0, help="input points (0: the profile's)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    det = load_section(params, "detector", DetectorConfig)
    prof = load_section(params, "profile.detector", DetectorTrainConfig)
    classes = ("Car",)
    cfg = DetectorNetConfig.build(classes, det, prof)
    if args.num_points:
        cfg = dataclasses.replace(cfg, num_points=args.num_points)
    targets = TargetConfig.build(det, prof)
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        clouds = Path(tmp) / "lidar.zarr"
        write_lidar_clouds(paths.frames, clouds, list(classes), ["train", "val"])
        train = CloudSet(clouds, paths.frames, "train", classes, train=True)
        val = CloudSet(clouds, paths.frames, "val", classes, train=False)
        ids = [i for i in range(len(train)) if len(train[i]["boxes"])][: args.frames]
        rpn = PointRCNN(cfg).rpn
        opt = torch.optim.Adam(rpn.parameters(), lr=args.lr)
        t0 = time.perf_counter()
        for step in range(1, args.steps + 1):
            samples = []
            for i in rng.choice(ids, min(args.batch, len(ids)), replace=False):
                s = train[int(i)]
                raw, inp = prepare_input(s["points"], cfg.num_points, cfg.use_confidence, rng, det.point_sampling())
                samples.append({"input": inp, "raw": raw, "boxes": s["boxes"], "box_class": s["box_class"]})
            loss = rpn_loss(rpn, collate(samples), cfg, targets, det.focal_alpha, det.focal_gamma)
            opt.zero_grad()
            loss["total"].backward()
            torch.nn.utils.clip_grad_norm_(rpn.parameters(), 1.0)
            opt.step()
            if step % 25 == 0:
                parts = " ".join(f"{k} {float(v.detach()):.3f}" for k, v in loss.items())
                print(f"step {step} ({time.perf_counter() - t0:.0f} s): {parts}", flush=True)
        print(f"train ({len(ids)} fitted frames): {report(rpn, train, ids, cfg, det, rng)}")
        print(f"val (20 frames): {report(rpn, val, list(range(min(20, len(val)))), cfg, det, rng)}")


if __name__ == "__main__":
    main()
