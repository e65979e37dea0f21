"""Stage detect@<group>: the trained PointRCNN on the group's clouds of every split but train. Fanned out
by shard (:mod:`pipeline.shards`, ``fanout.shards``):

    python -m stages.detect --group car --shard K   # stage detect_shard@car-K: shard K's frames
                                                    # -> <paths.detections_dir>_shards/car/K
    python -m stages.detect --group car --merge     # stage detect@car: the shards -> paths.detections_dir
    python -m stages.detect --group car             # both in one process (every shard, then the merge)

Reads params.yaml: fanout, detector, profile.detector.threads, class_groups, seed.

The merge writes ``paths.detections_dir``/<group>.zarr (DETECTIONS schema: boxes, 2D boxes, alpha, score, class, and
the seconds per frame) and KITTI result files ``paths.detections_dir``/<group>_txt/<split>/<id>.txt
(16 fields with the score; an empty file for a frame without detections), both built at temporary
paths and moved into place once complete, so a killed run leaves the previous outputs or none. Input
sampling is seeded per frame (``seed``, frame index), so detection is deterministic. A frame whose cloud has no point in the
area scope gets no detections (counted, printed, in the store's attributes). A model trained with the
confidence channel refuses clouds whose 4th channel holds something else. A detection whose projected
box lies wholly outside the left image (zero width or height after clipping) is dropped and counted: KITTI
result files need a 2D box inside the image. On labelled splits the store's ``summary`` attribute also
holds the recall of the GT boxes (3D IoU 0.5 / 0.7, all difficulties) by the RPN's proposals and by the
final detections: where the detector loses its objects (:mod:`pipeline.detector.diagnostics`). A shard
keeps these counts, per frame, in its ``records.json``; the merge combines them, so no number depends
on the shards.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.detector.config import DetectorConfig, DetectorTrainConfig
from pipeline.detector.data import CloudSet, EmptyScopeError, check_channel, check_confidence, prepare_input
from pipeline.detector.diagnostics import RecallCounter
from pipeline.detector.model import detect_batch, load_detector
from pipeline.geometry.boxes import alpha_from_ry, image_boxes, inside_image
from pipeline.geometry.calibration import Calibration
from pipeline.jsonio import write_json
from pipeline.kitti.labels import Labels, write_labels
from pipeline.shards import FanoutConfig, merge_stores, shard_dir, shard_frames
from pipeline.store import CLOUDS, DETECTIONS, FRAMES, StoreReader, StoreWriter, replace_dir
from pipeline.train.seeding import derive_seed
from stages.config import (
    PathsConfig,
    load_section,
    read_class_group,
    read_params,
    read_seed,
    stage_parser,
)
from stages.detector_common import clouds_path, set_threads
from stages.fanout import add_fanout_arguments, run_fanout

STREAM_DETECT = 11


def _rate(x: float | int | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def detect_shard(group: str, params: dict[str, Any], shard: int) -> dict[str, Any]:
    """Stage detect_shard@<group>-<shard>: the detector on the shard's frames of every split but train.

    Writes ``detections.zarr``, the KITTI result files ``txt/<split>/<id>.txt`` and ``records.json``
    (per split: frame and detection counts, seconds per frame, the best IoU of every GT box by the
    proposals and by the detections) to :func:`pipeline.shards.shard_dir`; returns the records.
    """
    paths = load_section(params, "paths", PathsConfig)
    det = load_section(params, "detector", DetectorConfig)
    fanout = load_section(params, "fanout", FanoutConfig)
    fanout.check(shard)
    set_threads(load_section(params, "profile.detector", DetectorTrainConfig))
    classes = tuple(read_class_group(params, group))
    seed = read_seed(params)
    model, meta = load_detector(Path(paths.detector_models) / f"{group}.pt")
    cfg = model.cfg
    if list(cfg.classes) != list(classes):
        raise ValueError(f"detector model of group {group!r} detects {list(cfg.classes)}, params say {list(classes)}")
    source = clouds_path(paths.clouds_dir, group)
    check_channel(str(meta.get("channel")), cfg.use_confidence, source)
    dcfg = det.detect_config()
    frames = StoreReader(paths.frames, FRAMES)
    clouds = StoreReader(source, CLOUDS)
    splits = [s for s in clouds.splits if s != "train"]
    ranges = shard_frames({s: clouds.split_ids[s] for s in splits}, shard, fanout.count)
    out_dir = shard_dir(paths.detections_dir, shard, group)
    staging = out_dir.with_name(f".{out_dir.name}.tmp")  # built here, moved into place once complete
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    records: dict[str, Any] = {}
    with StoreWriter(staging / "detections.zarr", DETECTIONS, producer="detect",
                     attrs={"classes": list(classes), "group": group}) as w:  # fmt: skip
        for split in splits:
            data = CloudSet(source, paths.frames, split, classes, train=False)
            fsplit = frames.split(split)
            indices = ranges[split]
            writer = w.split(split, [data.frame_ids[i] for i in indices])
            (staging / "txt" / split).mkdir(parents=True, exist_ok=True)
            empty, seconds, n_det, outside = 0, [], 0, 0
            recall = {"proposals": RecallCounter(), "detections": RecallCounter()}
            for j, i in enumerate(indices):
                fid = data.frame_ids[i]
                sample = data[i]
                pts = sample["points"]
                t = time.perf_counter()
                if cfg.use_confidence:
                    check_confidence(pts, fid, str(source))
                rng = np.random.default_rng(derive_seed(seed, STREAM_DETECT, i))
                try:
                    raw, inp = prepare_input(pts, cfg.num_points, cfg.use_confidence, rng, det.far_depth)
                    r = detect_batch(model.rpn, model.rcnn, torch.from_numpy(inp[None]), torch.from_numpy(raw[None]),
                                     dcfg, proposals=True)[0]  # fmt: skip
                except EmptyScopeError:
                    empty += 1
                    r = {"boxes": np.zeros((0, 7)), "score": np.zeros(0), "cls": np.zeros(0, np.int64),
                         "proposals": np.zeros((0, 7))}  # fmt: skip
                dt = time.perf_counter() - t
                proposals = r.pop("proposals")
                if data.has_labels:
                    recall["proposals"].add(sample["boxes"], proposals)
                    recall["detections"].add(sample["boxes"], r["boxes"])
                seconds.append(dt)
                calib = Calibration.from_array(fsplit.frame("calib", i))
                bbox = image_boxes(r["boxes"], calib, fsplit.image_shape(i))
                seen = inside_image(bbox)
                outside += int((~seen).sum())
                r = {k: v[seen] for k, v in r.items()}
                bbox = bbox[seen]
                alpha = alpha_from_ry(r["boxes"][:, 6], r["boxes"][:, 3], r["boxes"][:, 5]) if len(r["boxes"]) else \
                    np.zeros(0)  # fmt: skip
                writer.write(j, boxes={"box": r["boxes"].astype(np.float32), "bbox": bbox,
                                       "alpha": alpha.astype(np.float32), "score": r["score"].astype(np.float32),
                                       "type": r["cls"].astype(np.uint8)},
                             seconds=np.float64(dt))  # fmt: skip
                labels = Labels(type=np.array([classes[int(c)] for c in r["cls"]]), truncated=np.zeros(len(bbox)),
                                occluded=np.zeros(len(bbox)), alpha=alpha, bbox=bbox,
                                dimensions=r["boxes"][:, 0:3], location=r["boxes"][:, 3:6],
                                rotation_y=r["boxes"][:, 6], score=r["score"])  # fmt: skip
                write_labels(staging / "txt" / split / f"{fid}.txt", labels)
                n_det += len(bbox)
            records[split] = {"frames": len(indices), "detections": n_det, "empty_cloud_frames": empty,
                              "dropped_outside_image": outside, "has_labels": bool(data.has_labels),
                              "seconds": [float(x) for x in seconds],
                              "best_iou": {k: v.values() for k, v in recall.items()}}  # fmt: skip
    write_json(staging / "records.json", {"shard": shard, "of": fanout.count, "group": group, "splits": records})
    replace_dir(staging, out_dir)
    return records


def summarize_records(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``summary`` of the merged detections from the shards' records (in shard order): counts
    summed, seconds averaged over every frame, recall over every GT box."""
    summary: dict[str, Any] = {}
    for split in parts[0]:
        recs = [p[split] for p in parts]
        seconds = [x for r in recs for x in r["seconds"]]
        recall = {"proposals": RecallCounter(), "detections": RecallCounter()}
        for r in recs:
            for k, counter in recall.items():
                counter.extend(r["best_iou"][k])
        has_labels = all(r["has_labels"] for r in recs)
        summary[split] = {**{k: int(sum(r[k] for r in recs)) for k in ("frames", "detections", "empty_cloud_frames",
                                                                        "dropped_outside_image")},
                          **({"recall": {k: v.result() for k, v in recall.items()}} if has_labels else {}),
                          "seconds_per_frame": float(np.mean(seconds)) if seconds else 0.0}  # fmt: skip
    return summary


def merge(group: str, params: dict[str, Any]) -> dict[str, Any]:
    """Stage detect@<group>: the shards -> ``paths.detections_dir``/<group>.zarr and <group>_txt."""
    paths = load_section(params, "paths", PathsConfig)
    det = load_section(params, "detector", DetectorConfig)
    fanout = load_section(params, "fanout", FanoutConfig)
    parts = [shard_dir(paths.detections_dir, k, group) for k in fanout.shards]
    records = []
    for p in parts:
        rec = json.loads((p / "records.json").read_text())
        if rec.get("of") != fanout.count or rec.get("group") != group:
            raise ValueError(f"{p / 'records.json'}: written for group {rec.get('group')!r} and {rec.get('of')} shards, "
                             f"not {group!r} and fanout.shards {list(fanout.shards)}; re-run detect_shard")  # fmt: skip
        records.append(rec["splits"])
    summary = summarize_records(records)
    source = clouds_path(paths.clouds_dir, group)
    clouds = StoreReader(source, CLOUDS)
    final_txt = Path(paths.detections_dir) / f"{group}_txt"
    out_txt = final_txt.with_name(f".{final_txt.name}.tmp")
    shutil.rmtree(out_txt, ignore_errors=True)
    for split in summary:
        (out_txt / split).mkdir(parents=True, exist_ok=True)
        for p in parts:
            for f in sorted((p / "txt" / split).glob("*.txt")):
                shutil.copyfile(f, out_txt / split / f.name)
    merge_stores([p / "detections.zarr" for p in parts], Path(paths.detections_dir) / f"{group}.zarr", DETECTIONS,
                 producer="detect", expected={s: clouds.split_ids[s] for s in summary}, drop_attrs=("summary",),
                 attrs={"summary": summary})  # fmt: skip
    replace_dir(out_txt, final_txt)
    post_nms = det.test_proposals.post_nms
    for split, r in summary.items():
        print(f"detect@{group} {split}: {r['frames']} frames, {r['detections']} detections, {r['empty_cloud_frames']} "
              f"frames without points in scope, {r['dropped_outside_image']} detections outside the image dropped, "
              f"{r['seconds_per_frame']:.3f} s per frame")  # fmt: skip
        if "recall" in r:
            rp, rd = (r["recall"][k] for k in ("proposals", "detections"))
            print(f"detect@{group} {split}: recall of {rp['gt']} GT boxes at 3D IoU 0.5 / 0.7 by the RPN's "
                  f"{post_nms} proposals {_rate(rp['recall_0.5'])} / {_rate(rp['recall_0.7'])}, "
                  f"by the detections {_rate(rd['recall_0.5'])} / {_rate(rd['recall_0.7'])}")  # fmt: skip
    return summary


def detect(group: str, params: dict[str, Any]) -> dict[str, Any]:
    """Every shard of ``group``, then the merge, in this process; returns the merged summary."""
    for k in load_section(params, "fanout", FanoutConfig).shards:
        detect_shard(group, params, k)
    return merge(group, params)


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--group", required=True, help="class group (a key of params class_groups)")
    add_fanout_arguments(parser, "detect on this shard's frames only", "merge the group's shards")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    run_fanout(args, params, lambda k: detect_shard(args.group, params, k), lambda: merge(args.group, params))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
