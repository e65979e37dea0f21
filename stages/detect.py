"""Stage detect@<group>: the trained PointRCNN on the group's clouds of every split but train. Fanned out
by shard (:mod:`pipeline.shards`, ``fanout.shards``):

    python -m stages.detect --group car --shard K   # stage detect_shard@car-K: shard K's frames
                                                    # -> <paths.detections_dir>_shards/car/K
    python -m stages.detect --group car --merge     # stage detect@car: the shards -> paths.detections_dir
    python -m stages.detect --group car             # both in one process (every shard, then the merge)

Reads params.yaml: fanout, detector, profile.detector.threads, class_groups, seed.

The merge writes ``paths.detections_dir``/<group>.zarr (DETECTIONS schema: boxes, 2D boxes, alpha, score, class, and
the seconds per frame) and KITTI result files ``paths.detections_dir``/<group>_txt/<split>/<id>.txt
(16 fields with the score; an empty file for a frame without detections), both built at staging
paths and moved into place once complete (:func:`pipeline.store.staged_dir`), so a killed run leaves the
previous outputs or none. The per-frame loop is :mod:`pipeline.detector.run`: input sampling seeded per
frame, frames without points in the area scope counted, detections outside the image dropped and
counted. A model trained with the confidence channel refuses clouds whose 4th channel holds something
else. On labelled splits the store's ``summary`` attribute also
holds the recall of the GT boxes (3D IoU 0.5 / 0.7, all difficulties) by the RPN's proposals and by the
final detections: where the detector loses its objects (:mod:`pipeline.detector.diagnostics`). A shard
keeps these counts, per frame, in its ``records.json``; the merge combines them, so no number depends
on the shards.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.detector.config import DetectorConfig, DetectorTrainConfig
from pipeline.detector.merge import merge_detections, summarize_records
from pipeline.jsonio import write_json
from pipeline.shards import FanoutConfig, shard_dir, shard_frames
from pipeline.store import CLOUDS, StoreReader, staged_dir
from stages.config import PathsConfig, load_section, read_class_group, read_params, read_seed, stage_parser
from stages.detector_common import clouds_path, set_threads
from stages.fanout import add_fanout_arguments, run_fanout


def _rate(x: float | int | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def detect_shard(group: str, params: dict[str, Any], shard: int) -> dict[str, Any]:
    """Stage detect_shard@<group>-<shard>: the detector on the shard's frames of every split but train.

    Writes ``detections.zarr``, the KITTI result files ``txt/<split>/<id>.txt`` and ``records.json``
    (:func:`pipeline.detector.run.detect_store`'s records) to :func:`pipeline.shards.shard_dir`; returns
    the records.
    """
    # the network (torch), imported here: the merge stage reads stores only
    from pipeline.detector.model import load_detector
    from pipeline.detector.run import check_model, detect_store

    paths = load_section(params, "paths", PathsConfig)
    det = load_section(params, "detector", DetectorConfig)
    fanout = load_section(params, "fanout", FanoutConfig)
    fanout.check(shard)
    set_threads(load_section(params, "profile.detector", DetectorTrainConfig))
    classes = tuple(read_class_group(params, group))
    model_path = Path(paths.detector_models) / f"{group}.pt"
    model, meta = load_detector(model_path)
    source = clouds_path(paths.clouds_dir, group)
    check_model(model, meta, model_path, classes, source)
    clouds = StoreReader(source, CLOUDS)
    splits = [s for s in clouds.splits if s != "train"]
    ranges = shard_frames({s: clouds.split_ids[s] for s in splits}, shard, fanout.count)
    with staged_dir(shard_dir(paths.detections_dir, shard, group)) as staging:
        records = detect_store(model, source, paths.frames, staging, classes, det, read_seed(params), ranges,
                               attrs={"group": group})  # fmt: skip
        write_json(staging / "records.json", {"shard": shard, "of": fanout.count, "group": group, "splits": records})
    return records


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
    with staged_dir(Path(paths.detections_dir) / f"{group}_txt") as txt:
        merge_detections(parts, Path(paths.detections_dir) / f"{group}.zarr", txt, clouds_path(paths.clouds_dir, group),
                         summary)  # fmt: skip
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
