"""Does a cloud's confidence channel tell the detector which points to trust?

    python benchmarks/diag_cloud_confidence.py                      # the workspace's val clouds
    python benchmarks/diag_cloud_confidence.py --clouds <car.zarr>  # another run's store

For the foreground points (``kind`` 0) of every frame of the split, a point is "placed" when it lies inside
a GT box of the group's classes (optionally enlarged by ``--margin`` m) and "stray" otherwise (streaks
behind a car, points of a missed or badly placed depth). Prints how many points are placed, the mean and
quantiles of the confidence of each kind, and the AUC of the confidence as a score that separates placed
from stray points (0.5: the channel carries no information on placement; 1: every placed point is more
confident than every stray one), pooled and per distance band. The confidence is the 4th channel of the
store's points, in [0, 1].
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pipeline.clouds.metrics import enlarge_boxes
from pipeline.geometry.boxes import points_in_boxes
from pipeline.kitti.labels import columns_to_labels
from pipeline.store import CLOUDS, FRAMES, StoreReader
from stages.config import PathsConfig, load_section, read_params

BANDS = ((0.0, 20.0), (20.0, 40.0), (40.0, np.inf))


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """Area under the ROC curve of score ``pos`` (positives) against ``neg`` (negatives), ties counted
    half (the Mann-Whitney U statistic over ``len(pos) * len(neg)``); NaN when either is empty."""
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    scores = np.concatenate([pos, neg])
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores), np.float64)
    sorted_scores = scores[order]
    # average ranks over ties
    _, first, counts = np.unique(sorted_scores, return_index=True, return_counts=True)
    avg = first + (counts - 1) / 2.0 + 1.0
    ranks[order] = np.repeat(avg, counts)
    u = ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2.0
    return float(u / (len(pos) * len(neg)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--clouds", help="clouds store (default: <clouds_dir>/car.zarr of the params)")
    ap.add_argument("--split", default="val")
    ap.add_argument("--classes", default="Car,Van", help="GT classes whose boxes count as placed")
    ap.add_argument("--margin", type=float, default=0.0, help="m added to every box side")
    args = ap.parse_args()
    params = read_params(Path(args.params))
    paths = load_section(params, "paths", PathsConfig)
    store = Path(args.clouds) if args.clouds else Path(paths.clouds_dir) / "car.zarr"
    clouds = StoreReader(store, CLOUDS).split(args.split)
    frames = StoreReader(paths.frames, FRAMES).split(args.split)
    classes = args.classes.split(",")
    conf: dict[bool, list[np.ndarray]] = {True: [], False: []}
    depth: dict[bool, list[np.ndarray]] = {True: [], False: []}
    for i in range(len(clouds.frame_ids)):
        values = np.asarray(clouds.ragged("points", i, "values"), np.float64)
        kind = np.asarray(clouds.ragged("points", i, "kind"))
        fg = values[kind == 0]
        labels = columns_to_labels(frames.ragged("labels", i, "values"), frames.ragged("labels", i, "type"))
        boxes = labels.boxes()[np.isin(labels.type, classes)]
        if len(boxes) and len(fg):
            placed = points_in_boxes(fg[:, :3], enlarge_boxes(boxes, args.margin)).any(axis=1)
        else:
            placed = np.zeros(len(fg), bool)
        for flag in (True, False):
            conf[flag].append(fg[placed == flag, 3])
            depth[flag].append(fg[placed == flag, 2])
    c = {k: np.concatenate(v) for k, v in conf.items()}
    z = {k: np.concatenate(v) for k, v in depth.items()}
    n = len(c[True]) + len(c[False])
    print(f"{store} ({args.split}, {len(clouds.frame_ids)} frames): {n} foreground points, "
          f"{len(c[True]) / max(n, 1):.1%} inside a {'/'.join(classes)} box (margin {args.margin} m)")
    for flag, name in ((True, "placed"), (False, "stray")):
        q = np.quantile(c[flag], [0.1, 0.5, 0.9]) if len(c[flag]) else [np.nan] * 3
        print(f"  {name:7s} confidence mean {c[flag].mean() if len(c[flag]) else np.nan:.3f}, "
              f"p10/p50/p90 {q[0]:.3f}/{q[1]:.3f}/{q[2]:.3f}, > 0.5 {np.mean(c[flag] > 0.5):.1%}")
    print(f"  AUC placed vs stray: {auc(c[True], c[False]):.3f}")
    for lo, hi in BANDS:
        sel = {k: (z[k] >= lo) & (z[k] < hi) for k in z}
        m = int(sel[True].sum() + sel[False].sum())
        print(f"  {lo:4.0f}-{hi:<4.0f} m: {m:8d} points, {sel[True].sum() / max(m, 1):.1%} placed, "
              f"AUC {auc(c[True][sel[True]], c[False][sel[False]]):.3f}")


if __name__ == "__main__":
    main()
