"""Stage evaluate: KITTI object evaluation of the detections of every trained class group on val.

    python -m stages.evaluate     # reads params.yaml: profile.stereo_groups, class_groups, data.name, data.synth.scale

Merges the groups' detections (``paths.detections_dir``/<group>.zarr) frame by frame into KITTI result
files ``paths.detection_results``/<split>/<id>.txt (every split but train: a submission-ready
set for test), evaluates val against the frames store's labels with the devkit's rules (R11 and R40,
strict and loose overlaps, bbox / bev / 3d / aos, the classes of the trained groups) and writes
``paths.metrics_dir``/detection.json (AP with ``n_valid_gt`` beside it, the height limits used, and
``recall_val``: per group, the val GT recall at 3D IoU 0.5 / 0.7 by the RPN's proposals and by the
final detections, as stage detect measured it) and
precision-recall curves under ``paths.plots_dir``/detection/. For synthetic data rendered at
``data.synth.scale``, the 2D minimum heights of easy / moderate / hard (40 / 25 / 25 px) are scaled by
it, so "moderate" selects the same objects as at full resolution; the output says so. Every output is
written at a staging path beside it and moved into place once all are complete, so a failed or killed
run leaves the previous outputs (or none).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.kitti import DIFFICULTIES, MIN_HEIGHT, evaluate
from pipeline.jsonio import write_json
from pipeline.kitti.labels import Labels, columns_to_labels, write_labels
from pipeline.progress import summary_line
from pipeline.store import DETECTIONS, FRAMES, StoreReader, staged_dir
from pipeline.synth.config import SynthConfig
from stages.config import (
    DataConfig,
    PathsConfig,
    ProfileConfig,
    load_section,
    read_class_group,
    read_params,
    stage_parser,
)


def _labels_of(split: Any, i: int, classes: list[str]) -> Labels:
    boxes = split.ragged("boxes", i, "box").astype(np.float64).reshape(-1, 7)
    n = len(boxes)
    return Labels(type=np.array([classes[int(t)] for t in split.ragged("boxes", i, "type")], dtype="<U16"),
                  truncated=np.zeros(n), occluded=np.zeros(n), alpha=split.ragged("boxes", i, "alpha"),
                  bbox=split.ragged("boxes", i, "bbox"), dimensions=boxes[:, :3], location=boxes[:, 3:6],
                  rotation_y=boxes[:, 6], score=split.ragged("boxes", i, "score"))  # fmt: skip


def _concat(tables: list[Labels]) -> Labels:
    if not tables:
        return Labels(score=np.zeros(0))
    return Labels(**{f: np.concatenate([getattr(t, f) for t in tables]) for f in
                     ("type", "truncated", "occluded", "alpha", "bbox", "dimensions", "location", "rotation_y",
                      "score")})  # fmt: skip


def pr_rows(curves: dict[str, Any], cls: str) -> list[dict[str, float]]:
    """41-point precision at recall i / 40 for every setting, metric and difficulty of one class."""
    rows = []
    for k in range(41):
        row: dict[str, float] = {"recall": k / 40}
        for setting, per_metric in curves[cls].items():
            for metric, per_diff in per_metric.items():
                for diff, values in per_diff.items():
                    row[f"{metric}_{diff}_{setting}"] = float(values[k])
        rows.append(row)
    return rows


def run(params: dict[str, Any]) -> dict[str, Any]:
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    groups = list(profile.stereo_groups)
    classes = [c for g in groups for c in read_class_group(params, g)]
    eval_classes = [c for c in classes if c in ("Car", "Pedestrian", "Cyclist")]
    data = load_section(params, "data", DataConfig)
    scale = float(load_section(params, "data.synth", SynthConfig).scale) if data.name == "synthetic" else 1.0
    min_height = [h * scale for h in MIN_HEIGHT]
    frames = StoreReader(paths.frames, FRAMES)
    stores = {g: StoreReader(Path(paths.detections_dir) / f"{g}.zarr", DETECTIONS) for g in groups}
    splits = [s for s in stores[groups[0]].splits]
    # the result files and the curves, each built beside its folder and swapped in once both are complete
    with staged_dir(paths.detection_results) as staging, staged_dir(Path(paths.plots_dir) / "detection") as plots_tmp:
        seconds: dict[str, float] = {}
        result: dict[str, Any] = {}
        for split in splits:
            readers = {g: stores[g].split(split) for g in groups}
            ids = readers[groups[0]].frame_ids
            for g, r in readers.items():
                if r.frame_ids != ids:
                    raise ValueError(f"detections of groups {groups[0]} and {g} list different {split} frames")
                seconds[f"{g}_{split}"] = float(np.mean(r.all_frames("seconds"))) if len(ids) else 0.0
            (staging / split).mkdir(parents=True, exist_ok=True)
            dets = []
            for i, fid in enumerate(ids):
                merged = _concat([_labels_of(readers[g], i, list(stores[g].attrs["classes"])) for g in groups])  # type: ignore[arg-type]
                write_labels(staging / split / f"{fid}.txt", merged)
                dets.append(merged)
            if split != "val":
                continue
            fsplit = frames.split("val")
            if fsplit.frame_ids != ids:
                raise ValueError(f"{paths.frames}: val frames differ from the detections' val frames")
            gt = [columns_to_labels(fsplit.ragged("labels", i, "values"), fsplit.ragged("labels", i, "type"))
                  for i in range(len(ids))]  # fmt: skip
            result = evaluate(gt, dets, classes=eval_classes, frame_ids=ids, curves=True, min_height=min_height)
        if not result:
            raise ValueError(f"{paths.detections_dir}: no val split to evaluate")
        note = (f"2D minimum heights {min_height} px: the devkit's {list(MIN_HEIGHT)} scaled by data.synth.scale={scale}"
                if scale != 1.0 else f"2D minimum heights {list(MIN_HEIGHT)} px (the devkit's)")  # fmt: skip
        curves = result.pop("curves")
        # where the detector loses its objects: val GT recall by the RPN's proposals and by the detections
        recall = {g: stores[g].attrs.get("summary", {}).get("val", {}).get("recall") for g in groups}
        metrics = {"classes": eval_classes, "groups": groups, "height_rule": note, "recall_val": recall,
                   "headline": {c: {f"{m}_{r}_{s}_moderate": result["ap"][c][s][m][r]["moderate"]
                                    for m in ("bev", "3d") for r in ("R11", "R40") for s in ("strict", "loose")}
                                for c in eval_classes},
                   **result}  # fmt: skip
        for c in eval_classes:
            (plots_tmp / f"pr_{c}.json").write_text(json.dumps(pr_rows(curves, c), indent=0) + "\n")
    write_json(Path(paths.metrics_dir) / "detection.json", metrics)  # last, in one rename
    print(f"evaluate: {result['n_frames']} val frames; {note}")
    # wall-clock timings stay out of the committed metrics (they differ on every run)
    print("detect seconds per frame: " + ", ".join(f"{k} {v:.3f}" for k, v in seconds.items()))
    for c in eval_classes:  # one line per class: the moderate R40 APs (every AP is in detection.json)
        print(summary_line(f"evaluate {c}", "val", **{k: v for k, v in metrics["headline"][c].items() if "_R40_" in k},
                           **{f"GT {d}": result["n_valid_gt"][c][d] for d in DIFFICULTIES}), flush=True)  # fmt: skip
    return metrics


def main(argv: list[str] | None = None) -> int:
    args = stage_parser(__doc__ or "").parse_args(argv)
    run(read_params(args.params))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
