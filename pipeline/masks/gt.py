"""Ground-truth instance masks projected from 3D labels, as in MonoPSR (Ku, Pon, Waslander, CVPR 2019).

Each pixel of the completed depth map is back-projected into the rect camera frame; a pixel belongs to
a labelled object when its point lies inside the object's *inflated* 3D box and the pixel lies inside
the label's 2D box. Boxes are inflated per class (factors on l, w, h below), with the bottom kept at
the label's bottom while the height grows upwards, and then the bottom is lifted by ``lift`` (5 cm)
so that road points just under the object stay out. Where boxes overlap, the nearer object wins: it
occludes the farther one in the image, so a contested pixel most likely shows the nearer surface.

Shapes: H x W images; N labelled objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.framewise import map_frames
from pipeline.geometry.boxes import points_in_boxes
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import focal_length, image_to_rect, stereo_baseline
from pipeline.kitti.labels import CLASSES, Labels, columns_to_labels
from pipeline.store import DEFAULT_SHARD_BYTES, DEPTH_GT, FRAMES, MASKS, StoreReader

# (l, w, h) inflation factors per class (MonoPSR).
INFLATION: dict[str, tuple[float, float, float]] = {
    "Car": (1.25, 1.25, 1.1),
    "Van": (1.1, 1.1, 1.05),
    "Truck": (1.1, 1.1, 1.05),
    "Cyclist": (1.1, 1.1, 1.05),
    "Pedestrian": (1.0, 1.0, 1.05),
    "Person_sitting": (1.0, 1.0, 1.05),
    "Tram": (1.0, 1.1, 1.05),
    "Misc": (1.05, 1.05, 1.05),
}
BOTTOM_LIFT = 0.05  # metres
DISTANCE_BANDS = ((0.0, 20.0), (20.0, 40.0), (40.0, float("inf")))


@dataclass
class InstanceMasks:
    """``instance`` (H, W) uint16, 0 = background, k > 0 = row k - 1 of the table; ``type`` (K,) uint8
    class index into ``pipeline.kitti.labels.CLASSES``; ``label_index`` (K,) int32 label row;
    ``score`` (K,) float32 (1 for ground truth)."""

    instance: np.ndarray
    type: np.ndarray
    label_index: np.ndarray
    score: np.ndarray


def inflate_boxes(labels: Labels, lift: float = BOTTOM_LIFT) -> np.ndarray:
    """(N, 7) camera boxes of ``labels`` inflated per class and lifted by ``lift`` metres (rect frame).

    l and w grow about the box centre, h grows upwards from the bottom; then the bottom rises by
    ``lift`` (the box loses that much height). Classes without factors are not inflated.
    """
    boxes = labels.boxes()
    factors = np.array([INFLATION.get(str(t), (1.0, 1.0, 1.0)) for t in labels.type]).reshape(-1, 3)
    out = boxes.copy()
    out[:, 2] *= factors[:, 0]  # l
    out[:, 1] *= factors[:, 1]  # w
    out[:, 0] = np.maximum(boxes[:, 0] * factors[:, 2] - lift, 0.0)  # h, bottom lifted
    out[:, 4] -= lift  # y points down: the bottom moves up
    return out


def project_instance_masks(labels: Labels, depth: np.ndarray, P2: np.ndarray,
                           lift: float = BOTTOM_LIFT) -> InstanceMasks:  # fmt: skip
    """Instance masks of one frame.

    ``labels``: the frame's labels (DontCare rows are skipped); ``depth`` (H, W) float32 completed depth,
    metres, 0 = invalid; ``P2`` (3, 4) left-camera projection. Objects are processed nearest first
    (distance of the bottom centre from the camera) and a pixel keeps the first object that claims it.
    """
    h, w = depth.shape
    instance = np.zeros((h, w), np.uint16)
    keep = np.flatnonzero(labels.type != "DontCare")
    boxes = inflate_boxes(labels.select(keep), lift)
    order = np.argsort(np.hypot(labels.location[keep, 0], labels.location[keep, 2]), kind="stable")
    types, label_rows = [], []
    for rank in order:
        row = int(keep[rank])
        left, top, right, bottom = labels.bbox[row]
        u0, v0 = max(int(np.floor(left)), 0), max(int(np.floor(top)), 0)
        u1, v1 = min(int(np.ceil(right)) + 1, w), min(int(np.ceil(bottom)) + 1, h)
        if u1 <= u0 or v1 <= v0:
            continue
        vv, uu = np.mgrid[v0:v1, u0:u1]
        # pixel centres inside the 2D box (KITTI boxes are in pixel coordinates of the centres)
        inside_2d = (uu >= left) & (uu <= right) & (vv >= top) & (vv <= bottom)
        d = depth[v0:v1, u0:u1]
        cand = inside_2d & (d > 0) & (instance[v0:v1, u0:u1] == 0)
        if not cand.any():
            continue
        x, y, z = image_to_rect(uu[cand].astype(np.float64), vv[cand].astype(np.float64),
                                d[cand].astype(np.float64), P2)  # fmt: skip
        inside = points_in_boxes(np.column_stack([x, y, z]), boxes[rank : rank + 1])[:, 0]
        if not inside.any():
            continue
        types.append(CLASSES.index(str(labels.type[row])))
        label_rows.append(row)
        region = instance[v0:v1, u0:u1].copy()
        region.reshape(-1)[np.flatnonzero(cand)[inside]] = len(types)
        instance[v0:v1, u0:u1] = region
    k = len(types)
    return InstanceMasks(instance, np.array(types, np.uint8), np.array(label_rows, np.int32), np.ones(k, np.float32))


def foreground_mask(instance: np.ndarray, types: np.ndarray, classes: list[str] | tuple[str, ...]) -> np.ndarray:
    """(H, W) bool: pixels of instances whose class is in ``classes``."""
    wanted = np.array([CLASSES[int(t)] in classes for t in types], dtype=bool)
    lookup = np.concatenate([[False], wanted])
    return lookup[instance]


def box_coverage(masks: InstanceMasks, labels: Labels) -> list[tuple[str, float, float]]:
    """Per labelled (non-DontCare) object: (class, distance m, fraction of its 2D box covered by its mask)."""
    h, w = masks.instance.shape
    by_row = {int(r): k + 1 for k, r in enumerate(masks.label_index)}
    out = []
    for row in np.flatnonzero(labels.type != "DontCare"):
        left, top, right, bottom = labels.bbox[row]
        u0, v0 = max(int(np.ceil(left)), 0), max(int(np.ceil(top)), 0)
        u1, v1 = min(int(np.floor(right)) + 1, w), min(int(np.floor(bottom)) + 1, h)
        area = max(u1 - u0, 0) * max(v1 - v0, 0)
        if area == 0:
            continue
        k = by_row.get(int(row))
        covered = 0 if k is None else int((masks.instance[v0:v1, u0:u1] == k).sum())
        dist = float(np.hypot(labels.location[row, 0], labels.location[row, 2]))
        out.append((str(labels.type[row]), dist, covered / area))
    return out


def summarize_coverage(records: list[tuple[str, float, float]]) -> dict[str, dict[str, dict[str, float]]]:
    """Mean coverage and object count per class and distance band: ``{class: {"0-20m": {...}}}``."""
    summary: dict[str, dict[str, dict[str, float]]] = {}
    for cls in sorted({r[0] for r in records}):
        bands: dict[str, dict[str, float]] = {}
        for lo, hi in DISTANCE_BANDS:
            vals = [c for t, d, c in records if t == cls and lo <= d < hi]
            name = f"{lo:g}-{hi:g}m" if np.isfinite(hi) else f"{lo:g}m+"
            bands[name] = {"mean_coverage": float(np.mean(vals)) if vals else float("nan"), "objects": len(vals)}
        summary[cls] = bands
    return summary


def right_view_labels(labels: Labels, calib: Calibration) -> Labels:
    """``labels`` with 2D boxes moved into the right image by the disparity of each box's location.

    ``u_right = u_left - f_u b / z`` (z: rect-frame depth of the bottom centre, metres); rows stay
    aligned in a rectified pair. DontCare rows are left as they are (they are skipped anyway).
    """
    shifted = labels.select(np.arange(len(labels)))
    z = labels.location[:, 2].astype(np.float64)
    ok = (labels.type != "DontCare") & (z > 0)
    disparity = np.zeros(len(labels))
    disparity[ok] = focal_length(calib)[0] * stereo_baseline(calib) / z[ok]
    shifted.bbox[:, [0, 2]] -= disparity[:, None].astype(np.float32)
    return shifted


def merge_views(left: InstanceMasks, right: InstanceMasks) -> tuple[InstanceMasks, np.ndarray]:
    """One instance table for both views: left ids are kept, objects seen only on the right are appended.

    Returns the left masks with the merged table and the right instance map renumbered to it.
    """
    rows = list(left.label_index)
    types = list(left.type)
    lookup = np.zeros(len(right.label_index) + 1, np.uint16)
    for k, (row, cls) in enumerate(zip(right.label_index, right.type, strict=True), start=1):
        if row not in rows:
            rows.append(row)
            types.append(cls)
        lookup[k] = rows.index(row) + 1
    merged = InstanceMasks(left.instance, np.array(types, np.uint8), np.array(rows, np.int32),
                           np.ones(len(rows), np.float32))  # fmt: skip
    return merged, lookup[right.instance]


def _frame_masks(frames: str, depth_gt: str, lift: float, split: str, index: int) -> dict[str, Any]:
    fr = StoreReader(frames, FRAMES).split(split)
    gt = StoreReader(depth_gt, DEPTH_GT).split(split)
    calib = Calibration.from_array(fr.frame("calib", index))
    labels = columns_to_labels(fr.ragged("labels", index, "values"), fr.ragged("labels", index, "type"))
    left = project_instance_masks(labels, gt.map("dense", index), calib.P2, lift)
    right = project_instance_masks(right_view_labels(labels, calib), gt.map("dense_right", index), calib.P3, lift)
    masks, instance_right = merge_views(left, right)
    table = {"type": masks.type, "label_index": masks.label_index, "score": masks.score}
    return {"instance": masks.instance, "instance_right": instance_right, "instances": table,
            "_coverage": box_coverage(left, labels)}  # fmt: skip


def build_masks_gt(frames: str | Path, depth_gt: str | Path, out: str | Path, lift: float = BOTTOM_LIFT,
                   splits: list[str] | None = None, workers: int = 1, shard_bytes: int = DEFAULT_SHARD_BYTES,
                   progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Write GT instance masks of the labelled ``splits`` (default: all splits with labels) to ``out``.

    Returns the 2D-box coverage summary per split, class and distance band (:func:`summarize_coverage`).
    """
    store = StoreReader(frames, FRAMES)
    chosen = splits or [s for s in store.splits if store.split(s).has("labels")]
    for s in chosen:
        if not store.split(s).has("labels"):
            raise ValueError(f"{frames}: split {s!r} has no labels; GT masks need labels")
    ids = {s: store.split_ids[s] for s in chosen}
    shapes = {s: store.split(s).map_shape for s in chosen}
    records: dict[str, list[tuple[str, float, float]]] = {s: [] for s in chosen}
    fn = partial(_frame_masks, str(frames), str(depth_gt), lift)
    map_frames(fn, out, MASKS, "mask_gt", ids, map_shapes=shapes,
               attrs={"classes": list(CLASSES), "source": "labels", "lift": lift,
                      "inflation": {k: list(v) for k, v in INFLATION.items()}},
               workers=workers, shard_bytes=shard_bytes, progress=progress,
               on_result=lambda s, _i, r: records[s].extend(r["_coverage"]))  # fmt: skip
    return {s: summarize_coverage(r) for s, r in records.items()}
