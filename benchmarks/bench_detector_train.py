"""Benchmark of one detector training step, part by part (one thread): the data path per sample (the
stores' read, GT sampling, global augmentation, input sampling), then a forward and backward step of the
RPN and of the RCNN (the RPN fixed) on batches of that data.

    python benchmarks/bench_detector_train.py                                   # params.yaml's car clouds
    python benchmarks/bench_detector_train.py --group ped_cyc --model data/models/detector/ped_cyc.pt

Run it after `dvc repro` (it reads ``paths.clouds_dir``/<group>.zarr and ``paths.frames``). Without
``--model`` the networks are freshly initialised (seed 0): the RCNN then trains on the RPN's first, poor
proposals, which costs about what trained ones do. The train_detector stage splits each batch over its
``profile.detector.nproc`` processes; a step here is the whole batch on one thread.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.detector.config import AugmentConfig, DetectorConfig, DetectorNetConfig, DetectorTrainConfig, TargetConfig
from pipeline.detector.data import CloudSet, GTDatabase, TrainingAugment
from pipeline.detector.model import PointRCNN, RCNNPhase, collate, load_detector, rcnn_loss, rpn_loss
from stages.config import PathsConfig, load_section, read_class_group, read_params


def _median_ms(times: list[float]) -> str:
    return f"{1000 * statistics.median(times):.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--params", default=None, help="params file (default params.yaml)")
    parser.add_argument("--group", default="car", help="class group: its clouds store and its classes")
    parser.add_argument("--model", default=None, help="a trained detector (.pt) for the RCNN's proposals")
    parser.add_argument("--samples", type=int, default=48, help="training samples for the data path")
    parser.add_argument("--steps", type=int, default=6, help="timed steps per network (one warm-up before)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    det = load_section(params, "detector", DetectorConfig)
    prof = load_section(params, "profile.detector", DetectorTrainConfig)
    classes = tuple(read_class_group(params, args.group))
    cfg = DetectorNetConfig.build(classes, det, prof)
    clouds = Path(paths.clouds_dir) / f"{args.group}.zarr"
    plain = CloudSet(clouds, paths.frames, "train", classes, train=True)
    cached = CloudSet(clouds, paths.frames, "train", classes, train=True, cache_bytes=2**40)
    n = min(args.samples, len(plain))
    read = []
    for i in range(n):
        t = time.perf_counter()
        cached[i]  # the first read fills the cache: the stores' cost
        read.append(time.perf_counter() - t)
    db = GTDatabase.build(cached, det.augment.gt_sample_min_points) if det.augment.gt_sampling else None
    augment = TrainingAugment(cfg, AugmentConfig.build(det, prof), db, det.point_sampling())
    rng = np.random.default_rng(0)
    aug = []
    for i in range(n):
        t = time.perf_counter()
        augment(cached[i], rng)
        aug.append(time.perf_counter() - t)
    print(f"{clouds} (train, {len(plain)} frames), GT database {len(db) if db else 0} objects, one thread")
    print(f"data path per sample: stores' read {_median_ms(read)} (once per frame with the cache, every epoch "
          f"without), augmentation and sampling {_median_ms(aug)}")  # fmt: skip
    if args.model:
        model, _ = load_detector(args.model)
    else:
        torch.manual_seed(0)
        model = PointRCNN(cfg)
    bs = prof.rpn.batch_size
    batches = [collate([augment(cached[(bs * k + j) % n], rng) for j in range(bs)]) for k in range(args.steps + 1)]
    targets = TargetConfig.build(det, prof)
    model.rpn.train()
    opt = torch.optim.Adam(model.rpn.parameters(), 1e-4)
    rpn_times = []
    for k, b in enumerate(batches):
        t = time.perf_counter()
        loss = rpn_loss(model.rpn, b, cfg, targets, det.focal_alpha, det.focal_gamma)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if k:
            rpn_times.append(time.perf_counter() - t)
    phase = RCNNPhase(model.rpn, model.rcnn, det.train_proposals, targets).train()
    opt = torch.optim.Adam(phase.rcnn.parameters(), 1e-4)
    rcnn_times = []
    for k, b in enumerate(batches):
        t = time.perf_counter()
        loss = rcnn_loss(phase, b)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if k:
            rcnn_times.append(time.perf_counter() - t)
    print(f"RPN step (batch {bs}, forward + backward + Adam): {statistics.median(rpn_times):.3f} s")
    print(f"RCNN step (batch {bs}, the RPN's proposals included): {statistics.median(rcnn_times):.3f} s")
    print(f"a step's data path ({bs} samples, cached): {bs * statistics.median(aug):.3f} s")


if __name__ == "__main__":
    main()
