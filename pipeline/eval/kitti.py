"""KITTI object evaluation: AP of 2D boxes, BEV and 3D boxes and AOS, as the official devkit computes it.

A port of the semantics of the KITTI object devkit's ``cpp/evaluate_object.cpp``:

* classes Car, Pedestrian, Cyclist; a ground truth counts for a difficulty when its 2D box is more
  than 40 / 25 / 25 px high (the devkit ignores ``height <= MIN_HEIGHT``), its occlusion at most 0 / 1 / 2 and its truncation at most 0.15 / 0.3 /
  0.5 (easy / moderate / hard, so moderate includes easy); other GT of the class and the neighbour
  classes (Van for Car, Person_sitting for Pedestrian) are ignored: they may absorb a detection;
  detections whose height truncated to an integer is below the limit are ignored; DontCare regions absorb unmatched detections;
* a match needs an overlap strictly above the minimum: "strict" 0.7 / 0.5 / 0.5 (Car / Pedestrian /
  Cyclist) for every metric, "loose" the same for bbox and 0.5 / 0.25 / 0.25 for bev and 3d;
* the 41 score thresholds chosen from the true-positive scores, precision interpolated over higher
  recall, AP in percent over 11 recall positions (R11: 0, 0.1, ..., 1) and over 40 (R40: 1/40 .. 1);
  AOS (orientation similarity) only on the 2D boxes, as the devkit does.

Where the devkit would divide by zero or skip a class with no detections, the AP is 0. AOS is not
computed (``None``) when any detection has the devkit's "no orientation" alpha of -10.
Matching and precision live in :mod:`pipeline.eval.kitti_match`, overlaps in
:mod:`pipeline.geometry.iou`.

Command line::

    python -m pipeline.eval.kitti --gt LABEL_DIR --det RESULT_DIR [--split FILE] [--classes Car ...] \
        [--min-height 40 25 25] --out metrics.json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval import kitti_match as km
from pipeline.geometry import iou
from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.labels import Labels, read_labels
from pipeline.kitti.layout import read_split

CLASSES = ("Car", "Pedestrian", "Cyclist")
NEIGHBOUR_CLASS = {"Car": "Van", "Pedestrian": "Person_sitting"}
DIFFICULTIES = ("easy", "moderate", "hard")
MIN_HEIGHT = (40.0, 25.0, 25.0)  # pixels, per difficulty
MAX_OCCLUSION = (0, 1, 2)
MAX_TRUNCATION = (0.15, 0.3, 0.5)
METRICS = ("bbox", "bev", "3d", "aos")
BOX_METRICS = ("bbox", "bev", "3d")
# Minimum overlap per setting, metric and class (the devkit's MIN_OVERLAP; "loose" is its other row).
MIN_OVERLAP: dict[str, dict[str, dict[str, float]]] = {
    "strict": {m: {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5} for m in BOX_METRICS},
    "loose": {
        "bbox": {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5},
        "bev": {"Car": 0.5, "Pedestrian": 0.25, "Cyclist": 0.25},
        "3d": {"Car": 0.5, "Pedestrian": 0.25, "Cyclist": 0.25},
    },
}
NO_ALPHA = -10.0  # a detection's alpha meaning "no orientation given": AOS is then not computed


@dataclass(frozen=True)
class _Flat:
    """All frames concatenated (see the glossary of :mod:`pipeline.eval.kitti_match`)."""

    gt_off: np.ndarray
    det_off: np.ndarray
    pair_off: np.ndarray
    gt_type: np.ndarray  # (G,) str
    gt_height: np.ndarray  # (G,) float64 px
    gt_occluded: np.ndarray  # (G,) int
    gt_truncated: np.ndarray  # (G,) as stored (compared in that precision: 0.15 stays 0.15)
    gt_alpha: np.ndarray  # (G,) float64 rad
    is_dc: np.ndarray  # (G,) bool
    det_type: np.ndarray  # (D,) str
    det_height: np.ndarray  # (D,) float64 px
    det_score: np.ndarray  # (D,) float64
    det_alpha: np.ndarray  # (D,) float64 rad
    overlap: dict[str, np.ndarray]  # metric -> (P,) IoU
    dc_overlap: dict[str, np.ndarray]  # metric -> (P,) fraction of the detection inside the GT box


def _concat(tables: Sequence[Labels], name: str) -> np.ndarray:
    return np.concatenate([getattr(t, name) for t in tables]) if tables else np.zeros(0)


def _flatten(gt: Sequence[Labels], det: Sequence[Labels]) -> _Flat:
    gt_off = np.concatenate([[0], np.cumsum([len(t) for t in gt])]).astype(np.int64)
    det_off = np.concatenate([[0], np.cumsum([len(t) for t in det])]).astype(np.int64)
    gt_bbox = np.concatenate([t.bbox for t in gt]).astype(np.float64)
    det_bbox = np.concatenate([t.bbox for t in det]).astype(np.float64)
    gt_box = np.concatenate([t.boxes() for t in gt])
    det_box = np.concatenate([t.boxes() for t in det])
    ia, ib, pair_off = iou.pairs_within_frames(det_off, gt_off)
    inter = iou.bev_intersection_pairs(det_box, gt_box, ia, ib)
    overlap: dict[str, np.ndarray] = {}
    dc_overlap: dict[str, np.ndarray] = {}
    criteria: tuple[tuple[iou.Criterion, dict[str, np.ndarray]], ...] = (
        ("union", overlap),
        ("a", dc_overlap),
    )
    for crit, out in criteria:
        out["bbox"] = iou.box2d_overlap_pairs(det_bbox, gt_bbox, ia, ib, crit)
        out["bev"] = iou.bev_overlap_pairs(det_box, gt_box, ia, ib, crit, inter)
        out["3d"] = iou.box3d_overlap_pairs(det_box, gt_box, ia, ib, crit, inter)
    gt_type = np.concatenate([t.type for t in gt])
    return _Flat(
        gt_off=gt_off, det_off=det_off, pair_off=pair_off, gt_type=gt_type,
        gt_height=gt_bbox[:, 3] - gt_bbox[:, 1], gt_occluded=_concat(gt, "occluded"),
        gt_truncated=_concat(gt, "truncated"), gt_alpha=_concat(gt, "alpha").astype(np.float64),
        is_dc=gt_type == "DontCare", det_type=np.concatenate([t.type for t in det]),
        det_height=np.abs(det_bbox[:, 3] - det_bbox[:, 1]),
        det_score=np.concatenate([np.zeros(0) if t.score is None else t.score for t in det]).astype(np.float64),
        det_alpha=_concat(det, "alpha").astype(np.float64), overlap=overlap, dc_overlap=dc_overlap,
    )  # fmt: skip


def _flags(flat: _Flat, cls: str, difficulty: int, min_height: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The devkit's ``cleanData``: (G,) ``ignored_gt`` and (D,) ``ignored_det`` int8 in {-1, 0, 1}.

    The height rules differ on purpose, as in the devkit: a ground truth is too small when its 2D box
    height is at most the limit (``height <= MIN_HEIGHT``), a detection when its height, truncated to
    an integer, is below it (``int(height) < MIN_HEIGHT``).
    """
    own = flat.gt_type == cls
    neighbour = flat.gt_type == NEIGHBOUR_CLASS.get(cls, "")
    max_trunc = np.asarray(MAX_TRUNCATION[difficulty], flat.gt_truncated.dtype)
    too_hard = (
        (flat.gt_occluded > MAX_OCCLUSION[difficulty])
        | (flat.gt_truncated > max_trunc)
        | (flat.gt_height <= min_height[difficulty])
    )
    ignored_gt = np.full(len(own), -1, np.int8)
    ignored_gt[neighbour | (own & too_hard)] = 1
    ignored_gt[own & ~too_hard] = 0
    ignored_det = np.where(flat.det_type == cls, 0, -1).astype(np.int8)
    ignored_det[np.floor(flat.det_height) < min_height[difficulty]] = 1  # heights are |y2 - y1| >= 0
    return ignored_gt, ignored_det


def _curves(
    flat: _Flat, metric: str, ignored_gt: np.ndarray, ignored_det: np.ndarray, min_overlap: float
) -> tuple[np.ndarray, np.ndarray]:
    """(41,) interpolated precision and orientation-similarity curves for one class and difficulty."""
    ov = flat.overlap[metric]
    scores = km.tp_scores(
        flat.gt_off, flat.det_off, flat.pair_off, ignored_gt, ignored_det, flat.det_score, ov, min_overlap
    )
    n_gt = int(np.count_nonzero(ignored_gt == 0))
    if n_gt == 0 or len(scores) == 0:
        return np.zeros(km.N_SAMPLE_PTS), np.zeros(km.N_SAMPLE_PTS)
    thresholds = km.get_thresholds(scores, n_gt)
    tp, fp, _, sim = km.pr_counts(
        flat.gt_off, flat.det_off, flat.pair_off, ignored_gt, ignored_det, flat.is_dc, flat.det_score,
        ov, flat.dc_overlap[metric], min_overlap, thresholds, flat.gt_alpha, flat.det_alpha,
    )  # fmt: skip
    return km.precision_curves(tp, fp, sim)


def _check_inputs(
    gt: Sequence[Labels], det: Sequence[Labels], classes: Sequence[str], frame_ids: Sequence[str] | None
) -> list[str]:
    if len(gt) != len(det):
        raise ValueError(f"{len(gt)} ground-truth frames but {len(det)} detection frames")
    if len(gt) == 0:
        raise ValueError("no frames to evaluate")
    ids = [str(i) for i in frame_ids] if frame_ids is not None else [str(i) for i in range(len(gt))]
    if len(ids) != len(gt):
        raise ValueError(f"{len(ids)} frame ids for {len(gt)} frames")
    for c in classes:
        if c not in CLASSES:
            raise ValueError(f"unknown evaluation class {c!r}; the devkit evaluates {', '.join(CLASSES)}")
    for fid, d in zip(ids, det):
        if d.score is None and len(d) > 0:
            raise ValueError(f"frame {fid}: detections have no score column")
    return ids


def evaluate(
    gt: Sequence[Labels], det: Sequence[Labels], classes: Sequence[str] = CLASSES,
    frame_ids: Sequence[str] | None = None, curves: bool = False, min_height: Sequence[float] = MIN_HEIGHT,
) -> dict[str, Any]:  # fmt: skip
    """KITTI AP of detections against ground truth, frame by frame.

    ``gt``: the label tables of F frames (with DontCare rows); ``det``: their result tables (with
    scores), in the same order; ``frame_ids`` name the frames in error messages. Returns
    ``{"ap": ap[class][strict|loose][bbox|bev|3d|aos][R11|R40][easy|moderate|hard]`` (percent; AOS
    ``None`` when any detection has alpha -10), ``"n_valid_gt": n[class][difficulty]``,
    ``"min_overlap": [setting][metric][class]``, ``"n_frames"``}, plus with ``curves`` the 41-point
    interpolated curves ``"curves"[class][setting][metric][difficulty]``.

    ``min_height``: the 2D box height limits (px) of easy, moderate and hard, default the devkit's
    (40, 25, 25); images rendered at a resolution scale s select the same objects with s x those.
    The result records them as ``"min_height"``.
    """
    _check_inputs(gt, det, classes, frame_ids)
    if len(min_height) != len(DIFFICULTIES) or not all(h > 0 for h in min_height):
        raise ValueError(f"min_height must be {len(DIFFICULTIES)} positive pixel heights, got {list(min_height)}")
    flat = _flatten(gt, det)
    compute_aos = not bool(np.any(flat.det_alpha == NO_ALPHA))
    ap: dict[str, Any] = {}
    n_valid: dict[str, Any] = {}
    out_curves: dict[str, Any] = {}
    for cls in classes:
        per_diff: list[dict[tuple[str, float], tuple[np.ndarray, np.ndarray]]] = []
        n_valid[cls] = {}
        for d, diff in enumerate(DIFFICULTIES):
            ignored_gt, ignored_det = _flags(flat, cls, d, min_height)
            n_valid[cls][diff] = int(np.count_nonzero(ignored_gt == 0))
            runs: dict[tuple[str, float], tuple[np.ndarray, np.ndarray]] = {}
            for setting in MIN_OVERLAP.values():  # a (metric, overlap) shared by settings runs once
                for metric in BOX_METRICS:
                    key = (metric, setting[metric][cls])
                    if key not in runs:
                        runs[key] = _curves(flat, metric, ignored_gt, ignored_det, key[1])
            per_diff.append(runs)
        ap[cls], out_curves[cls] = {}, {}
        for name, setting in MIN_OVERLAP.items():
            ap[cls][name], out_curves[cls][name] = {}, {}
            for metric in METRICS:
                box_metric = "bbox" if metric == "aos" else metric
                which = 1 if metric == "aos" else 0
                key = (box_metric, setting[box_metric][cls])
                curve = [per_diff[d][key][which] for d in range(len(DIFFICULTIES))]
                if metric == "aos" and not compute_aos:
                    ap[cls][name][metric] = {r: {diff: None for diff in DIFFICULTIES} for r in ("R11", "R40")}
                    continue
                ap[cls][name][metric] = {
                    "R11": {diff: km.ap_r11(c) for diff, c in zip(DIFFICULTIES, curve)},
                    "R40": {diff: km.ap_r40(c) for diff, c in zip(DIFFICULTIES, curve)},
                }
                out_curves[cls][name][metric] = {diff: c.tolist() for diff, c in zip(DIFFICULTIES, curve)}
    result: dict[str, Any] = {
        "ap": ap, "n_valid_gt": n_valid, "n_frames": len(gt), "min_height": [float(h) for h in min_height],
        "min_overlap": {s: {m: {c: v[m][c] for c in classes} for m in BOX_METRICS} for s, v in MIN_OVERLAP.items()},
    }  # fmt: skip
    if curves:
        result["curves"] = out_curves
    return result


def evaluate_dirs(
    gt_dir: str | Path, det_dir: str | Path, split_ids: Sequence[str] | None = None,
    classes: Sequence[str] = CLASSES, curves: bool = False, min_height: Sequence[float] = MIN_HEIGHT,
) -> dict[str, Any]:  # fmt: skip
    """:func:`evaluate` on ``gt_dir/<id>.txt`` labels and ``det_dir/<id>.txt`` results.

    ``split_ids``: the frames to evaluate (default: every label file). A frame without a result file
    has no detections; a missing label file or a malformed file raises :class:`KittiFormatError`
    naming it.
    """
    gt_dir, det_dir = Path(gt_dir), Path(det_dir)
    if not gt_dir.is_dir():
        raise KittiFormatError(gt_dir, "label directory not found")
    if not det_dir.is_dir():
        raise KittiFormatError(det_dir, "result directory not found")
    ids = sorted(p.stem for p in gt_dir.glob("*.txt")) if split_ids is None else list(split_ids)
    if not ids:
        raise KittiFormatError(gt_dir, "no label files")
    gt = [read_labels(gt_dir / f"{i}.txt", with_score=False) for i in ids]
    det = []
    for i in ids:
        path = det_dir / f"{i}.txt"
        det.append(read_labels(path, with_score=True) if path.exists() else Labels(score=np.zeros(0)))
    return evaluate(gt, det, classes=classes, frame_ids=ids, curves=curves, min_height=min_height)


def format_summary(result: dict[str, Any]) -> str:
    """Devkit-style text: per class and overlap setting, ``bbox/bev/3d/aos AP`` for R11 and for R40."""
    lines = []
    for cls, per_setting in result["ap"].items():
        for setting, per_metric in per_setting.items():
            mo = result["min_overlap"][setting]
            for rec in ("R11", "R40"):
                lines.append(
                    f"{cls} AP_{rec}@{mo['bbox'][cls]:.2f}, {mo['bev'][cls]:.2f}, {mo['3d'][cls]:.2f}"
                    f" ({setting}):"
                )
                for metric in METRICS:
                    vals = per_metric[metric][rec]
                    text = ", ".join("n/a" if vals[d] is None else f"{vals[d]:.4f}" for d in DIFFICULTIES)
                    lines.append(f"{metric:<4} AP:{text}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="KITTI object evaluation (devkit semantics).")
    parser.add_argument("--gt", required=True, help="directory of KITTI label files (label_2)")
    parser.add_argument("--det", required=True, help="directory of KITTI result files (with scores)")
    parser.add_argument("--split", help="file of frame ids to evaluate (default: every label file)")
    parser.add_argument("--classes", nargs="+", default=list(CLASSES), choices=CLASSES)
    parser.add_argument("--out", required=True, help="metrics JSON to write")
    parser.add_argument("--curves", action="store_true", help="also write the 41-point curves")
    parser.add_argument("--min-height", nargs=3, type=float, default=list(MIN_HEIGHT), metavar=("EASY", "MOD", "HARD"),
                        help="2D box height limits in pixels (default: the devkit's 40 25 25)")
    args = parser.parse_args(argv)
    split = read_split(args.split) if args.split else None
    if split == []:
        raise KittiFormatError(args.split, "split file lists no frames")
    result = evaluate_dirs(args.gt, args.det, split, classes=args.classes, curves=args.curves,
                           min_height=args.min_height)  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(format_summary(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
