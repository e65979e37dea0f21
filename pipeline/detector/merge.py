"""The merge of the detector's shards (stage ``detect@<group>``): the shards' records summarised to the
numbers of one run over every frame (:func:`summarize_records`), their KITTI result files and detection
stores joined (:func:`merge_detections`). Nothing here runs the network (that is :mod:`pipeline.detector.run`),
so the merge stage does not load torch.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.detector.diagnostics import RecallCounter
from pipeline.shards import merge_stores
from pipeline.store import CLOUDS, DETECTIONS, StoreReader

#: The per-split counts of a shard's records, summed by the merge.
COUNTS = ("frames", "detections", "empty_cloud_frames", "dropped_outside_image")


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
        summary[split] = {**{k: int(sum(r[k] for r in recs)) for k in COUNTS},
                          **({"recall": {k: v.result() for k, v in recall.items()}} if has_labels else {}),
                          "seconds_per_frame": float(np.mean(seconds)) if seconds else 0.0}  # fmt: skip
    return summary


def merge_detections(parts: list[Path], out_store: str | Path, out_txt: str | Path, clouds: str | Path,
                     summary: dict[str, Any]) -> None:  # fmt: skip
    """Merge the shard folders ``parts`` (in shard order, each written by :func:`pipeline.detector.run.detect_store`): their
    result files into ``out_txt``/<split>/ (a folder the caller stages) and their stores into
    ``out_store`` with the merged ``summary`` attribute; every split of ``summary`` must hold exactly the
    frames of that split of the clouds store."""
    out_txt = Path(out_txt)
    for split in summary:
        (out_txt / split).mkdir(parents=True, exist_ok=True)
        for p in parts:
            for f in sorted((p / "txt" / split).glob("*.txt")):
                shutil.copyfile(f, out_txt / split / f.name)
    split_ids = StoreReader(clouds, CLOUDS).split_ids
    merge_stores([p / "detections.zarr" for p in parts], out_store, DETECTIONS, producer="detect",
                 expected={s: split_ids[s] for s in summary}, drop_attrs=("summary",),
                 attrs={"summary": summary})  # fmt: skip
