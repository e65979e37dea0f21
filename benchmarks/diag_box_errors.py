"""Diagnostic: which part of a detection's box holds its 3D IoU down -- centre, height, size or heading?

Run: ``python benchmarks/diag_box_errors.py --labels <root>/training/label_2 --results <dir of result files>
[--classes Pedestrian Cyclist] [--height-scale 0.5] [--threshold 0.5]``

Reads KITTI-format files only (a label directory and a directory of result files with scores, e.g. a
detection stage's ``<paths.detections_dir>/<group>_txt/val``), so it answers for any run, on synthetic data
or KITTI. Every moderate ground truth of a class (the devkit's rule: 2D height above 25 px times
``--height-scale``, the synthetic data's ``data.synth.scale``; occlusion at most 1; truncation at most 0.3)
is matched to the detection of its class of largest 3D IoU; a match needs IoU >= 0.1 (else the object is
missed). Printed per class: the objects, matched and at ``--threshold``; per box component the median and
mean absolute error of (detection - ground truth) over the matches, in metres (the heading in radians,
folded by a half turn as the devkit's box overlap is); and the what-if: the share of matches at
``--threshold`` when a component is replaced by its ground-truth value, so the component that caps the
class's AP reads as the largest gain. Writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pipeline.eval.kitti import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT
from pipeline.geometry.iou import box3d_overlap
from pipeline.kitti.labels import read_labels

MODERATE = 1
# (name, columns of the (h, w, l, x, y, z, ry) camera box replaced by the ground truth's)
WHAT_IF = (("nothing", ()), ("centre x, z", (3, 5)), ("centre y", (4,)), ("h", (0,)), ("w", (1,)), ("l", (2,)),
           ("heading", (6,)), ("l and heading", (2, 6)), ("all but heading", (0, 1, 2, 3, 4, 5)))  # fmt: skip
COMPONENTS = ("h", "w", "l", "x", "y", "z", "heading")


def matches(labels: Path, results: Path, cls: str, height_scale: float) -> tuple[int, np.ndarray, np.ndarray]:
    """Moderate ground truths of ``cls`` and their best detections, over every result file.

    Returns the number of moderate ground truths and the matched pairs' (M, 7) ground-truth and detection
    camera boxes ``(h, w, l, x, y, z, ry)`` (m, rad; rect camera frame)."""
    n_gt, gts, dets = 0, [], []
    for path in sorted(results.glob("*.txt")):
        gt = read_labels(labels / path.name)
        det = read_labels(path, with_score=True)
        height = gt.bbox[:, 3] - gt.bbox[:, 1]
        moderate = ((gt.type == cls) & (height > MIN_HEIGHT[MODERATE] * height_scale)
                    & (gt.occluded <= MAX_OCCLUSION[MODERATE]) & (gt.truncated <= MAX_TRUNCATION[MODERATE]))  # fmt: skip
        n_gt += int(moderate.sum())
        d = det.boxes()[det.type == cls]
        if not moderate.any() or not len(d):
            continue
        g = gt.boxes()[moderate]
        overlap = box3d_overlap(g, d)
        best = overlap.argmax(axis=1)
        hit = overlap[np.arange(len(g)), best] >= 0.1
        gts.append(g[hit])
        dets.append(d[best[hit]])
    empty = np.zeros((0, 7))
    return n_gt, np.concatenate(gts) if gts else empty, np.concatenate(dets) if dets else empty


def pair_iou(gt: np.ndarray, det: np.ndarray) -> np.ndarray:
    """(M,) 3D IoU of row i of ``gt`` with row i of ``det`` ((M, 7) camera boxes)."""
    return np.array([box3d_overlap(g[None], d[None])[0, 0] for g, d in zip(gt, det)])


def errors(gt: np.ndarray, det: np.ndarray) -> np.ndarray:
    """(M, 7) detection - ground truth per component (m; the heading folded into [-pi/2, pi/2), rad)."""
    e = det - gt
    e[:, 6] = (e[:, 6] + np.pi / 2) % np.pi - np.pi / 2
    return e


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--labels", type=Path, required=True, help="the ground-truth label_2 directory")
    ap.add_argument("--results", type=Path, required=True, help="a directory of KITTI result files (with scores)")
    ap.add_argument("--classes", nargs="+", default=["Car", "Pedestrian", "Cyclist"])
    ap.add_argument(
        "--height-scale", type=float, default=1.0, help="image scale of the 2D height rule (data.synth.scale)"
    )
    ap.add_argument("--threshold", type=float, default=0.5, help="3D IoU of a true positive (Car at KITTI: 0.7)")
    args = ap.parse_args()
    for cls in args.classes:
        n_gt, gt, det = matches(args.labels, args.results, cls, args.height_scale)
        if not n_gt:
            print(f"{cls}: no moderate ground truth")
            continue
        iou = pair_iou(gt, det)
        print(f"{cls}: {n_gt} moderate ground truths, {len(gt)} matched (3D IoU >= 0.1), "
              f"{int((iou >= args.threshold).sum())} at >= {args.threshold}")  # fmt: skip
        if not len(gt):
            continue
        err = errors(gt, det)
        low = iou < args.threshold
        print(f"  {'component':10s} {'median':>8s} {'mean |e|':>9s} {'mean |e| below':>15s}")
        for k, name in enumerate(COMPONENTS):
            below = f"{np.abs(err[low, k]).mean():15.3f}" if low.any() else f"{'-':>15s}"
            print(f"  {name:10s} {np.median(err[:, k]):+8.3f} {np.abs(err[:, k]).mean():9.3f} {below}")
        print(f"  share of the matches at >= {args.threshold} with the ground truth's ...")
        for name, cols in WHAT_IF:
            fixed = det.copy()
            fixed[:, list(cols)] = gt[:, list(cols)]
            print(f"    {name:16s} {(pair_iou(gt, fixed) >= args.threshold).mean():.2f}")


if __name__ == "__main__":
    main()
