"""Per-frame figures of the report, read from the stores: BEV views of chosen val frames and the split vs
single depth comparison on one car (the paper's Fig. 1). Drawing is :mod:`pipeline.report.figures`'.

Stores read (schemas in :mod:`pipeline.store`): the frames store (FRAMES: calib, labels), the clouds of
each class group ``<clouds_dir>/<group>.zarr`` (CLOUDS: points, 4th channel the stereo confidence), the
detections ``<detections_dir>/<group>.zarr`` (DETECTIONS), and for the comparison two disparity folders
``<dir>/<group>.zarr`` (DISPARITY) of two experiments plus the GT masks (MASKS) that pick the car's pixels.
Whatever input is absent is skipped with the reason, as the report does for absent metrics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import stereo_baseline
from pipeline.geometry.points import disparity_to_points
from pipeline.report.figures import bev_view, depth_comparison
from pipeline.store import (
    CLOUDS,
    DETECTIONS,
    DISPARITY,
    FRAMES,
    MASKS,
    SplitReader,
    StoreError,
    StoreReader,
    StoreSchema,
)

SPLIT = "val"
_BOX = slice(7, 14)  # label values fields 8..14: h, w, l, x, y, z, ry (store.LABEL_COLUMNS)


@dataclass(frozen=True)
class SceneInputs:
    """Where the per-frame figures read from.

    ``frames``: the frames store; ``clouds_dir`` / ``detections_dir``: folders of ``<group>.zarr``;
    ``class_groups``: {group: class names}, the groups drawn in order; ``bev_frames``: val frames drawn
    per group (0: none). ``compare``: ``(label, disparity folder)`` of the two depth estimates of the
    comparison (e.g. single then split decoders), with ``masks_gt`` the GT masks store; empty: skipped.
    """

    frames: str
    clouds_dir: str
    detections_dir: str
    class_groups: dict[str, list[str]]
    bev_frames: int = 2
    masks_gt: str | None = None
    compare: list[tuple[str, str]] = field(default_factory=list)
    compare_group: str = "car"
    compare_why_not: str = "no two disparity stores were given (--split-disparity and --single-disparity)"


def gt_boxes(frames: SplitReader, index: int, classes: list[str], wanted: list[str]) -> np.ndarray:
    """(G, 7) camera boxes (rect frame, metres, rad) of frame ``index``'s labels whose class is in ``wanted``;
    ``classes``: the store's class list that label ``type`` indexes."""
    if not frames.has("labels"):
        return np.zeros((0, 7))
    values = frames.ragged("labels", index)
    types = frames.ragged("labels", index, "type")
    if not len(types):
        return np.zeros((0, 7))
    keep = np.isin(np.asarray(classes, dtype=object)[types.astype(np.int64)], wanted)
    return np.asarray(values[keep][:, _BOX], dtype=np.float64).reshape(-1, 7)


def _classes(store: StoreReader) -> list[str]:
    """The store's class list (root attribute ``classes``) that ``type`` columns index."""
    classes: Any = store.attrs.get("classes") or []
    return [str(c) for c in classes]


def _open(path: Path, schema: StoreSchema, what: str, skipped: dict[str, str], key: str) -> StoreReader | None:
    try:
        return StoreReader(path, schema)
    except StoreError as exc:
        why = f"no {what} ({exc})"
        skipped[key] = f"{skipped[key]}; {why}" if key in skipped else why
        return None


def _val(store: StoreReader, key: str, skipped: dict[str, str]) -> SplitReader | None:
    if SPLIT not in store.splits:
        skipped[key] = f"{store.path} has no {SPLIT} split"
        return None
    return store.split(SPLIT)


def choose_frames(frames: SplitReader, classes: list[str], wanted: list[str], ids: list[str], n: int) -> list[str]:
    """The first ``n`` of ``ids`` (val frames, in order) with a GT box of ``wanted``, then others to fill up."""
    index = {f: i for i, f in enumerate(frames.frame_ids)}
    ids = [f for f in ids if f in index]
    with_gt = [f for f in ids if len(gt_boxes(frames, index[f], classes, wanted))]
    return (with_gt + [f for f in ids if f not in with_gt])[:n]


def bev_figures(inputs: SceneInputs, out: Path) -> tuple[list[str], dict[str, str]]:
    """``bev_<group>_<frame>.png`` for ``inputs.bev_frames`` val frames of each group -> (names, skipped)."""
    names: list[str] = []
    skipped: dict[str, str] = {}
    if inputs.bev_frames <= 0:
        return names, skipped
    fstore = _open(Path(inputs.frames), FRAMES, "frames store", skipped, "bev")
    if fstore is None or (frames := _val(fstore, "bev", skipped)) is None:
        return names, skipped
    classes = _classes(fstore)
    for group, wanted in inputs.class_groups.items():
        key = f"bev_{group}"
        cstore = _open(Path(inputs.clouds_dir) / f"{group}.zarr", CLOUDS, "clouds store", skipped, key)
        dstore = _open(Path(inputs.detections_dir) / f"{group}.zarr", DETECTIONS, "detections store", skipped, key)
        if cstore is None or dstore is None:
            continue
        clouds, dets = _val(cstore, key, skipped), _val(dstore, key, skipped)
        if clouds is None or dets is None:
            continue
        det_index = {f: i for i, f in enumerate(dets.frame_ids)}
        cloud_index = {f: i for i, f in enumerate(clouds.frame_ids)}
        frame_index = {f: i for i, f in enumerate(frames.frame_ids)}
        both = [f for f in clouds.frame_ids if f in det_index]
        for frame_id in choose_frames(frames, classes, list(wanted), both, inputs.bev_frames):
            points = clouds.ragged("points", cloud_index[frame_id])
            boxes = dets.ragged("boxes", det_index[frame_id])
            scores = dets.ragged("boxes", det_index[frame_id], "score")
            gt = gt_boxes(frames, frame_index[frame_id], classes, list(wanted))
            name = f"bev_{group}_{frame_id}.png"
            title = (f"{group}, val frame {frame_id}: {len(points)} points, {len(gt)} GT (red), "
                     f"{len(boxes)} detections (green)")  # fmt: skip
            if bev_view(points[:, :3], points[:, 3], gt, boxes, out / name, title, det_scores=scores):
                names.append(name)
        if not any(n.startswith(f"{key}_") for n in names):
            skipped.setdefault(key, f"no val frame of {group} in both the clouds and the detections stores")
    return names, skipped


def car_points(disparity: np.ndarray, instance: np.ndarray, instance_id: int, calib: Calibration,
               max_depth: float = 80.0) -> np.ndarray:  # fmt: skip
    """(M, 3) rect-frame points (metres, Eq. 1) of the pixels of ``instance == instance_id`` whose disparity
    (px, (H, W), 0 = invalid) is valid; ``instance`` (H, W) the GT instance map of the same image."""
    if disparity.shape != instance.shape:
        raise ValueError(f"disparity {disparity.shape} and instance map {instance.shape} differ in shape")
    masked = np.where(instance == instance_id, disparity, 0.0)
    points, _ = disparity_to_points(masked, calib.P2, stereo_baseline(calib), min_disparity=1e-3, max_depth=max_depth)
    return points


def choose_car(frames: SplitReader, masks: SplitReader, classes: list[str], min_depth: float = 8.0,
               max_frames: int = 20) -> tuple[str, int, np.ndarray] | None:  # fmt: skip
    """(frame id, instance id, GT box (7,)) of the car with the most mask pixels among the first ``max_frames``
    val frames, preferring cars at least ``min_depth`` metres away (their depth smears most); None if none."""
    frame_index = {f: i for i, f in enumerate(frames.frame_ids)}
    best: tuple[tuple[bool, int], str, int, np.ndarray] | None = None  # ((far enough, pixels), frame, id, box)
    for i_mask, frame_id in enumerate(masks.frame_ids[:max_frames]):
        if frame_id not in frame_index or not frames.has("labels"):
            continue
        values = frames.ragged("labels", frame_index[frame_id])
        types = masks.ragged("instances", i_mask, "type")
        rows = masks.ragged("instances", i_mask, "label_index")
        counts = np.bincount(masks.map("instance", i_mask).ravel().astype(np.int64), minlength=len(types) + 1)
        for k, (t, row) in enumerate(zip(types, rows)):
            if row < 0 or row >= len(values) or classes[int(t)] != "Car" or not counts[k + 1]:
                continue
            box = np.asarray(values[row, _BOX], dtype=np.float64)
            rank = (bool(box[5] >= min_depth), int(counts[k + 1]))
            if best is None or rank > best[0]:
                best = (rank, frame_id, k + 1, box)
    return None if best is None else (best[1], best[2], best[3])


def comparison_figure(inputs: SceneInputs, out: Path) -> tuple[list[str], dict[str, str]]:
    """``fig1_depth_<group>.png``: one car's points from each of ``inputs.compare``'s disparity folders."""
    key = "fig1_depth"
    skipped: dict[str, str] = {}
    if len(inputs.compare) < 2:
        return [], {key: inputs.compare_why_not}
    if inputs.masks_gt is None:
        return [], {key: "no GT masks store to pick the car's pixels"}
    group = inputs.compare_group
    fstore = _open(Path(inputs.frames), FRAMES, "frames store", skipped, key)
    mstore = _open(Path(inputs.masks_gt), MASKS, "GT masks store", skipped, key)
    stores = [_open(Path(d) / f"{group}.zarr", DISPARITY, f"disparity store of {label!r}", skipped, key)
              for label, d in inputs.compare]  # fmt: skip
    if fstore is None or mstore is None or any(s is None for s in stores):
        return [], skipped
    frames, masks = _val(fstore, key, skipped), _val(mstore, key, skipped)
    splits = [_val(s, key, skipped) for s in stores if s is not None]
    if frames is None or masks is None or any(s is None for s in splits):
        return [], skipped
    chosen = choose_car(frames, masks, _classes(mstore))
    if chosen is None:
        return [], {key: "no car with a GT mask in the first val frames"}
    frame_id, instance_id, box = chosen
    calib = Calibration.from_array(frames.frame("calib", frames.frame_ids.index(frame_id)))
    instance = masks.map("instance", masks.frame_ids.index(frame_id))
    panels = []
    for (label, _), split in zip(inputs.compare, splits):
        assert split is not None
        if frame_id not in split.frame_ids:
            return [], {key: f"the disparity store of {label!r} has no val frame {frame_id}"}
        disparity = split.map("disparity", split.frame_ids.index(frame_id))
        panels.append((label, car_points(disparity, instance, instance_id, calib)))
    name = f"fig1_depth_{group}.png"
    title = f"One car ({box[5]:.1f} m away), val frame {frame_id}: points of its GT mask"
    if depth_comparison(panels, box, out / name, title) is None:
        return [], {key: f"no valid disparity on the car of frame {frame_id}"}
    return [name], {}


def scene_figures(inputs: SceneInputs, out: Path) -> tuple[list[str], dict[str, str]]:
    """Every per-frame figure into ``out``: (file names, {figure key: why it was skipped})."""
    names, skipped = bev_figures(inputs, out)
    more, why = comparison_figure(inputs, out)
    return names + more, {**skipped, **why}
