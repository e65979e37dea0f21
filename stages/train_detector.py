"""Stage train_detector@<group>: PointRCNN on the group's clouds -- the RPN, then the RCNN with the RPN fixed.

    python -m stages.train_detector --group car   # reads params.yaml: detector, profile.detector, class_groups, seed

Reads ``paths.clouds_dir``/<group>.zarr (train split) and the labels of ``paths.frames``; writes
``paths.detector_models``/<group>.pt (both networks, their config, the clouds' channel kind) and dvclive
logs under ``paths.logs_dir``/detector_<group>_{rpn,rcnn}. Both phases use Adam with true weight decay on
the one-cycle schedule (:mod:`pipeline.detector.schedule`), gradient clipping, and the shared loop's
seeding and exact resume (checkpoints in ``paths.checkpoints_dir``/detector_<group>/{rpn,rcnn}).
Frames whose cloud has no point inside the area scope are left out of training (counted in the
model's meta and printed); frames without GT boxes train as all-background.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from pipeline.detector.config import (
    AugmentConfig,
    DetectorConfig,
    DetectorNetConfig,
    DetectorTrainConfig,
    PhaseConfig,
    TargetConfig,
)
from pipeline.detector.data import AREA_SCOPE, CloudSet, GTDatabase, TrainingAugment, channel_kind, crop_to_scope
from pipeline.detector.model import PointRCNN, RCNNPhase, collate, rcnn_loss, rpn_loss, save_detector
from pipeline.detector.schedule import one_cycle_factory
from pipeline.train import (
    MetricLogger,
    TrainSchedule,
    distributed_context,
    fit,
    is_main_process,
    print_main,
    run_maybe_distributed,
    seed_everything,
)
from pipeline.train.data import batches_per_epoch
from stages.config import (
    PathsConfig,
    load_section,
    read_class_group,
    read_params,
    read_seed,
    stage_parser,
)
from stages.detector_common import clouds_path, set_threads


class UsableFrames(torch.utils.data.Dataset[dict[str, Any]]):
    """The frames of a :class:`CloudSet` that have points inside the area scope."""

    def __init__(self, base: CloudSet) -> None:
        self.base = base
        self.index = [i for i in range(len(base)) if len(crop_to_scope(base[i]["points"]))]
        self.skipped = len(base) - len(self.index)
        self.without_boxes = sum(1 for i in self.index if len(base[i]["boxes"]) == 0)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.base[self.index[i]]


def _schedule(phase: PhaseConfig, prof: DetectorTrainConfig, det: DetectorConfig, seed: int) -> TrainSchedule:
    return TrainSchedule(
        epochs=phase.epochs, batch_size=phase.batch_size, lr=phase.lr, checkpoint_every=prof.checkpoint_every,
        log_every=prof.log_every, num_workers=prof.num_workers, seed=seed, grad_clip=det.optim.grad_clip,
        drop_last=True,
    )  # fmt: skip


def _optimizer(schedule: TrainSchedule, n: int, det: DetectorConfig) -> Any:
    steps = schedule.epochs * batches_per_epoch(n, schedule.batch_size, schedule.drop_last)
    o = det.optim
    return one_cycle_factory(max(1, steps), o.div_factor, o.pct_start, (o.moms[0], o.moms[1]), o.weight_decay)


def train(group: str, params: dict[str, Any]) -> None:
    paths = load_section(params, "paths", PathsConfig)
    det = load_section(params, "detector", DetectorConfig)
    prof = load_section(params, "profile.detector", DetectorTrainConfig)
    set_threads(prof)
    classes = tuple(read_class_group(params, group))
    seed = read_seed(params)
    cfg = DetectorNetConfig.build(classes, det, prof)
    source = clouds_path(paths.clouds_dir, group)
    kind = channel_kind(source)
    base = CloudSet(source, paths.frames, "train", classes, train=True, cache_bytes=prof.cache_mb * 2**20)
    data = UsableFrames(base)
    if len(data) == 0:
        raise ValueError(f"{source}: no train frame has points inside the detector's area scope {AREA_SCOPE}")
    t0 = time.perf_counter()
    db = GTDatabase.build(base, det.augment.gt_sample_min_points) if det.augment.gt_sampling else None
    print_main(f"train_detector@{group}: {len(data)} train frames ({data.skipped} without points in scope left out, "
          f"{data.without_boxes} without GT boxes), GT database {len(db) if db else 0} objects "
          f"({time.perf_counter() - t0:.1f} s), channel 4 = {kind if cfg.use_confidence else 'unused'}")  # fmt: skip
    augment = TrainingAugment(cfg, AugmentConfig.build(det, prof), db, det.point_sampling())
    targets = TargetConfig.build(det, prof)
    seed_everything(seed)
    model = PointRCNN(cfg)
    ckpt = Path(paths.checkpoints_dir) / f"detector_{group}"
    key = {"group": group, "classes": list(classes), "detector": asdict(det), "profile": asdict(prof),
           "channel": kind}  # fmt: skip
    live = Path(paths.logs_dir)
    timings: dict[str, float] = {}

    # Both phases in one process group under torchrun: a group destroyed after the RPN and created
    # again for the RCNN hung now and then (one rank left waiting in init_process_group).
    with distributed_context(prof.device):
        # phase 1: the RPN
        s1 = _schedule(prof.rpn, prof, det, seed)
        t = time.perf_counter()
        r1 = fit(
            model.rpn, data, lambda m, b: rpn_loss(m, b, cfg, targets, det.focal_alpha, det.focal_gamma), s1, ckpt / "rpn",
            logger=MetricLogger(live / f"detector_{group}_rpn") if is_main_process() else None,
            optimizer_factory=_optimizer(s1, len(data), det), collate_fn=collate, augment=augment, device=prof.device,
            run_key={**key, "phase": "rpn"}, restart_on_mismatch=True, report=f"train_detector@{group} rpn",
        )  # fmt: skip
        timings["rpn_s"] = time.perf_counter() - t
        model.rpn.load_state_dict(r1.model.state_dict())

        # phase 2: the RCNN on the fixed RPN
        s2 = _schedule(prof.rcnn, prof, det, seed)
        phase = RCNNPhase(model.rpn, model.rcnn, det.train_proposals, targets)
        t = time.perf_counter()
        r2 = fit(
            phase, data, rcnn_loss, s2, ckpt / "rcnn",
            logger=MetricLogger(live / f"detector_{group}_rcnn") if is_main_process() else None,
            optimizer_factory=_optimizer(s2, len(data), det), collate_fn=collate, augment=augment, device=prof.device,
            run_key={**key, "phase": "rcnn", "rpn_steps": r1.step}, restart_on_mismatch=True,
            report=f"train_detector@{group} rcnn",
        )  # fmt: skip
        timings["rcnn_s"] = time.perf_counter() - t
    assert isinstance(r2.model, RCNNPhase)
    model.rcnn.load_state_dict(r2.model.rcnn.state_dict())
    if is_main_process():
        meta = {"group": group, "classes": list(classes), "channel": kind, "rpn_steps": r1.step,
                "rcnn_steps": r2.step, "train_frames": len(data), "skipped_frames": data.skipped,
                "frames_without_boxes": data.without_boxes, "gt_database": len(db) if db else 0, **timings,
                "rpn_history": r1.history, "rcnn_history": r2.history}  # fmt: skip
        save_detector(Path(paths.detector_models) / f"{group}.pt", model, json.loads(json.dumps(meta, default=float)))
        shutil.rmtree(ckpt, ignore_errors=True)
        print(f"train_detector@{group}: RPN {r1.step} steps in {timings['rpn_s']:.0f} s, "
              f"RCNN {r2.step} steps in {timings['rcnn_s']:.0f} s")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--group", required=True, help="class group (a key of params class_groups)")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    prof = load_section(params, "profile.detector", DetectorTrainConfig)
    return run_maybe_distributed(prof.nproc, lambda: train(args.group, params))


if __name__ == "__main__":
    raise SystemExit(main())
