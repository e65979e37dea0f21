"""Instance masks from external per-pixel label maps (PNG, Cityscapes train ids), with the paper's cyclist rule.

CG-Stereo (Sec. IV, "Semantic Segmentation"): the segmentation benchmark has separate *rider* and
*bicycle* classes where the detection benchmark has *Cyclist*, so "we dilate the rider masks and check
if they overlap with a bike mask. If there is an overlap, we keep the union of the original rider mask
and the bike mask as a cyclist mask. All other bike masks are discarded." Here:

* a label map is semantic, not instance-level: instances are the 8-connected components of each class
  (components smaller than ``min_area`` pixels are dropped);
* every rider component is dilated by a ``dilation`` x ``dilation`` square; each bicycle component it
  overlaps joins it. A bicycle component touched by two or more riders (two cyclists side by side: their
  bicycles are one component) is split between them, each pixel going to the nearest of those riders;
* bicycles no rider touches are dropped; person -> Pedestrian, car -> Car, truck and bus -> the classes
  of :data:`DEFAULT_CLASS_MAP` (the GT masks' class names);
* ``road`` (train id 0) is kept as a per-pixel map: the clouds stage fits the ground plane on it.

Cityscapes train ids: 0 road, 1 sidewalk, 2 building, 3 wall, 4 fence, 5 pole, 6 traffic light,
7 traffic sign, 8 vegetation, 9 terrain, 10 sky, 11 person, 12 rider, 13 car, 14 truck, 15 bus,
16 train, 17 motorcycle, 18 bicycle; 255 = unlabelled. Any other value is an error naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy import ndimage

from pipeline.framewise import map_frames
from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.images import read_label_map
from pipeline.store import DEFAULT_SHARD_BYTES, FRAMES, MASKS, StoreReader

TRAIN_IDS = ("road", "sidewalk", "building", "wall", "fence", "pole", "traffic light", "traffic sign",
             "vegetation", "terrain", "sky", "person", "rider", "car", "truck", "bus", "train", "motorcycle",
             "bicycle")  # fmt: skip
IGNORE_ID = 255
ROAD, PERSON, RIDER, CAR, TRUCK, BUS, BICYCLE = 0, 11, 12, 13, 14, 15, 18
# Cityscapes class -> detection class (names of pipeline.kitti.labels.CLASSES, as the GT masks hold)
DEFAULT_CLASS_MAP = {"person": "Pedestrian", "car": "Car", "truck": "Truck", "bus": "Truck"}


@dataclass(frozen=True)
class ExternalMaskOptions:
    """``dilation``: rider dilation kernel size (px, odd); ``min_area``: smallest kept component (px);
    ``class_map``: Cityscapes class name -> detection class name (rider+bicycle -> Cyclist always)."""

    dilation: int = 5
    min_area: int = 10
    class_map: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_CLASS_MAP))


@dataclass
class LabelMapMasks:
    """``instance`` (H, W) uint16 (0 = background, k = row k - 1); ``names`` (K,) detection class names;
    ``road`` (H, W) bool."""

    instance: np.ndarray
    names: list[str]
    road: np.ndarray


def check_label_map(label_map: np.ndarray, source: str, shape: tuple[int, int] | None = None,
                    frame: str | None = None) -> np.ndarray:  # fmt: skip
    """Validate a train-id map: 2-D, ``shape`` (H, W) when given, every value a train id or 255."""
    lab = np.asarray(label_map)
    if lab.ndim != 2:
        raise KittiFormatError(source, f"label map must be (H, W), got {lab.shape}", frame=frame)
    if shape is not None and lab.shape != tuple(shape):
        raise KittiFormatError(source, f"label map is {lab.shape[0]}x{lab.shape[1]} but the left image is "
                                       f"{shape[0]}x{shape[1]}", frame=frame)  # fmt: skip
    values = np.unique(lab)
    bad = values[(values >= len(TRAIN_IDS)) & (values != IGNORE_ID)]
    if len(bad):
        raise KittiFormatError(source, f"label map holds ids {bad.tolist()[:5]} outside the Cityscapes train-id "
                                       f"table (0..{len(TRAIN_IDS) - 1}, {IGNORE_ID})", frame=frame)  # fmt: skip
    return lab


def _components(mask: np.ndarray, min_area: int) -> tuple[np.ndarray, int]:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < min_area)
    small = small[small > 0]
    if len(small):
        lab[np.isin(lab, small)] = 0
        keep = np.unique(lab)
        keep = keep[keep > 0]
        remap = np.zeros(n, np.int32)
        remap[keep] = np.arange(1, len(keep) + 1)
        lab = remap[lab]
        n = len(keep) + 1
    return lab.astype(np.int32), n - 1


def fuse_cyclists(rider: np.ndarray, bicycle: np.ndarray, dilation: int, min_area: int = 1) -> np.ndarray:
    """(H, W) int32 cyclist instance map (0 = none, k = cyclist k) from (H, W) bool rider and bicycle masks.

    Each rider component is a cyclist; the bicycle components its dilated mask overlaps join it; a bicycle
    component shared by several riders is split by nearest rider pixel; other bicycle pixels are dropped.
    """
    riders, n_r = _components(rider, min_area)
    out = riders.copy()
    if n_r == 0:
        return out
    bikes, n_b = _components(bicycle, min_area)
    kernel = np.ones((dilation, dilation), np.uint8)
    touching: dict[int, list[int]] = {}
    for r in range(1, n_r + 1):
        grown = cv2.dilate((riders == r).astype(np.uint8), kernel).astype(bool)
        for b in np.unique(bikes[grown & (bikes > 0)]):
            touching.setdefault(int(b), []).append(r)
    if not touching:
        return out
    # nearest rider pixel of every pixel (only evaluated on shared bicycles)
    shared = [b for b, rs in touching.items() if len(rs) > 1]
    nearest = None
    if shared:
        _, (iy, ix) = ndimage.distance_transform_edt(riders == 0, return_indices=True)
        nearest = riders[iy, ix]
    for b, rs in touching.items():
        pix = (bikes == b) & (out == 0)
        if len(rs) == 1:
            out[pix] = rs[0]
        else:
            assert nearest is not None
            owner = nearest[pix]
            # a pixel whose nearest rider does not touch this bicycle goes to the first rider that does
            owner = np.where(np.isin(owner, rs), owner, rs[0])
            out[pix] = owner
    return out


def masks_from_label_map(label_map: np.ndarray, options: ExternalMaskOptions) -> LabelMapMasks:
    """Instance masks of one (H, W) train-id map (checked with :func:`check_label_map` first)."""
    lab = np.asarray(label_map)
    h, w = lab.shape
    instance = np.zeros((h, w), np.uint16)
    names: list[str] = []
    cyclists = fuse_cyclists(lab == RIDER, lab == BICYCLE, options.dilation, options.min_area)
    for k in range(1, int(cyclists.max()) + 1):
        pix = cyclists == k
        if pix.any():
            names.append("Cyclist")
            instance[pix] = len(names)
    ids = {name: TRAIN_IDS.index(name) for name in options.class_map}
    for name, target in options.class_map.items():
        comp, n = _components((lab == ids[name]) & (instance == 0), options.min_area)
        for k in range(1, n + 1):
            names.append(target)
            instance[comp == k] = len(names)
    return LabelMapMasks(instance, names, lab == ROAD)


def _frame(external_dir: str, frames: str, classes: tuple[str, ...], options: ExternalMaskOptions, split: str,
           index: int) -> dict[str, Any]:  # fmt: skip
    fr = StoreReader(frames, FRAMES).split(split)
    frame = fr.frame_ids[index]
    path = Path(external_dir) / f"{frame}.png"
    lab = check_label_map(read_label_map(path), str(path), fr.image_shape(index), frame)
    masks = masks_from_label_map(lab, options)
    types = np.array([classes.index(n) for n in masks.names], np.uint8)
    k = len(types)
    return {"instance": masks.instance, "road": masks.road,
            "instances": {"type": types, "label_index": np.full(k, -1, np.int32), "score": np.ones(k, np.float32)}}  # fmt: skip


def build_external_masks(external_dir: str | Path, frames: str | Path, out: str | Path, classes: list[str],
                         options: ExternalMaskOptions, splits: list[str], workers: int = 1,
                         shard_bytes: int = DEFAULT_SHARD_BYTES, progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Write masks from ``external_dir``/<frame id>.png for every frame of ``splits`` of the frames store.

    ``classes``: the class table of the store (the GT masks' ``classes`` attribute); every target of
    ``options.class_map`` and ``Cyclist`` must be in it. Returns instance counts per split and class.
    """
    external = Path(external_dir)
    if not external.is_dir():
        raise FileNotFoundError(f"masks.external_dir {external} is not a directory of label-map PNGs")
    for name in (*options.class_map.values(), "Cyclist"):
        if name not in classes:
            raise ValueError(f"class {name!r} of the external class map is not in the masks' classes {classes}")
    for name in options.class_map:
        if name not in TRAIN_IDS:
            raise ValueError(f"{name!r} is not a Cityscapes train-id class; expected one of {TRAIN_IDS}")
    if options.dilation < 1:
        raise ValueError(f"rider dilation must be >= 1 pixel, got {options.dilation}")
    store = StoreReader(frames, FRAMES)
    ids = {s: store.split_ids[s] for s in splits}
    for s, frame_ids in ids.items():  # every file first: a missing one fails before any work
        for f in frame_ids:
            if not (external / f"{f}.png").is_file():
                raise KittiFormatError(external / f"{f}.png", f"no label map for frame {f} of split {s}", frame=f)
    shapes = {s: store.split(s).map_shape for s in splits}
    counts: dict[str, dict[str, int]] = {s: {} for s in splits}

    def on_result(split: str, _i: int, r: dict[str, Any]) -> None:
        for t in r["instances"]["type"]:
            counts[split][classes[int(t)]] = counts[split].get(classes[int(t)], 0) + 1

    map_frames(partial(_frame, str(external), str(frames), tuple(classes), options), out, MASKS, "masks_external",
               ids, map_shapes=shapes,
               attrs={"classes": list(classes), "source": "external", "external_dir": str(external),
                      "dilation": options.dilation, "min_area": options.min_area, "class_map": options.class_map},
               workers=workers, shard_bytes=shard_bytes, progress=progress, on_result=on_result)  # fmt: skip
    return {"instances": counts}
