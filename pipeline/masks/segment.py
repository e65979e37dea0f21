"""Learned test-time masks: training data from the GT masks, prediction, instances, measurements.

The network (:mod:`pipeline.masks.segnet`) learns, per pixel, the class of the GT instance masks
(``masks_gt``: points of the completed depth inside the 3D labels) -- background or one of the object
classes of the GT masks' ``classes`` table (DontCare left out) -- so the same code serves synthetic
data and real KITTI. At test time the predicted class map becomes instances by **connected components
per class** (8-connected, components under ``min_area`` pixels dropped): a segmentation network gives
no instance identity, and no stage downstream needs one (stereo and clouds use the class masks).

Shapes: images (H, W, 3) uint8; class maps (H, W) int64, 0 = background, k = ``classes[k]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from pipeline.masks.segnet import SegNet, normalize_image
from pipeline.progress import track
from pipeline.store import DEFAULT_SHARD_BYTES, FRAMES, MASKS, StoreReader, StoreWriter

IGNORED_CLASSES = ("DontCare",)


def seg_classes(mask_classes: list[str]) -> tuple[str, ...]:
    """Output classes of the network: ``background`` + the GT masks' classes without DontCare."""
    return ("background", *[c for c in mask_classes if c not in IGNORED_CLASSES])


def class_map(instance: np.ndarray, types: np.ndarray, mask_classes: list[str], classes: tuple[str, ...]) -> np.ndarray:
    """(H, W) int64 class index (into ``classes``) of every pixel of an instance map."""
    lookup = np.zeros(len(types) + 1, np.int64)
    for k, t in enumerate(types, start=1):
        name = mask_classes[int(t)]
        lookup[k] = classes.index(name) if name in classes else 0
    return lookup[instance]


class SegFrameSet(Dataset[dict[str, Any]]):
    """Frames of ``split`` with the GT masks' per-pixel class; stores opened lazily per process."""

    def __init__(self, frames: str, masks: str, split: str, indices: list[int] | None = None) -> None:
        self.paths = (str(frames), str(masks))
        self.split = split
        store = StoreReader(masks, MASKS)
        self.mask_classes: list[str] = [str(c) for c in store.attrs["classes"]]  # type: ignore[union-attr]
        self.classes = seg_classes(self.mask_classes)
        n = len(StoreReader(frames, FRAMES).split(split))
        if store.split(split).frame_ids != StoreReader(frames, FRAMES).split(split).frame_ids:
            raise ValueError(f"{masks}: split {split!r} frames differ from those of {frames}")
        self.indices = list(range(n)) if indices is None else list(indices)
        self._readers: tuple[Any, Any] | None = None

    def __len__(self) -> int:
        return len(self.indices)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_readers"] = None
        return state

    def _open(self) -> tuple[Any, Any]:
        if self._readers is None:
            self._readers = (StoreReader(self.paths[0], FRAMES).split(self.split),
                             StoreReader(self.paths[1], MASKS).split(self.split))  # fmt: skip
        return self._readers

    def __getitem__(self, item: int) -> dict[str, Any]:
        frames, masks = self._open()
        i = self.indices[item]
        target = class_map(masks.map("instance", i), masks.ragged("instances", i, "type"), self.mask_classes,
                           self.classes)  # fmt: skip
        return {"frame": frames.frame_ids[i], "image": frames.map("left", i), "target": target}


def augment_seg(sample: dict[str, Any], rng: np.random.Generator, crop: tuple[int, int] | None,
                flip: bool = True, focus: float = 0.0, focus_classes: tuple[int, ...] = ()) -> dict[str, Any]:  # fmt: skip
    """Random crop (h, w) (padded with background when the image is smaller) and a horizontal flip with
    probability 1/2. With probability ``focus`` (when the target holds a pixel of one of ``focus_classes``,
    class indices) the crop is centred on a random such pixel instead (moved inside the image): small
    classes are seen more often. ``focus`` 0 draws nothing extra (the same crops as without it). Returns
    ``image`` (3, h, w) float32 normalised and ``target`` (h, w) int64."""
    image, target = sample["image"], sample["target"]
    h, w = target.shape
    ch, cw = crop if crop is not None else (h, w)
    if ch > h or cw > w:
        image = np.pad(image, ((0, max(ch - h, 0)), (0, max(cw - w, 0)), (0, 0)), mode="edge")
        target = np.pad(target, ((0, max(ch - h, 0)), (0, max(cw - w, 0))))
        h, w = target.shape
    centre = _focus_pixel(target, rng, focus, focus_classes) if focus > 0 else None
    if centre is None:
        y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
    else:
        y0, x0 = min(max(centre[0] - ch // 2, 0), h - ch), min(max(centre[1] - cw // 2, 0), w - cw)
    image, target = image[y0 : y0 + ch, x0 : x0 + cw], target[y0 : y0 + ch, x0 : x0 + cw]
    if flip and rng.random() < 0.5:
        image, target = image[:, ::-1], target[:, ::-1]
    return {"image": normalize_image(np.ascontiguousarray(image)), "target": torch.from_numpy(np.ascontiguousarray(target))}


def _focus_pixel(target: np.ndarray, rng: np.random.Generator, focus: float,
                 classes: tuple[int, ...]) -> tuple[int, int] | None:  # fmt: skip
    """(row, col) of a random pixel of ``classes`` in ``target`` with probability ``focus``, else None."""
    if rng.random() >= focus:
        return None
    rows, cols = np.nonzero(np.isin(target, classes))
    if len(rows) == 0:
        return None
    k = int(rng.integers(0, len(rows)))
    return int(rows[k]), int(cols[k])


def class_pixel_counts(dataset: SegFrameSet) -> np.ndarray:
    """(C,) int64 number of pixels of each of ``dataset.classes`` over the dataset's frames."""
    counts = np.zeros(len(dataset.classes), np.int64)
    for i in range(len(dataset)):
        counts += np.bincount(dataset[i]["target"].ravel(), minlength=len(dataset.classes))[: len(counts)]
    return counts


def class_weights(counts: np.ndarray, fg_weight: float, balance: float, cap: float) -> np.ndarray:
    """(C,) float64 cross-entropy weights: background (index 0) 1; object class c
    ``fg_weight * min((n_max / n_c) ** balance, cap)``, with ``n_c`` its pixel count and ``n_max`` that
    of the most frequent object class (inverse-frequency balancing; ``balance`` 0: every object class
    ``fg_weight``, 1: weights inversely proportional to the pixel counts). A class with no pixel gets
    ``fg_weight * cap`` (it is never a target, so its weight changes no loss)."""
    if balance < 0 or cap < 1:
        raise ValueError(f"class balance must be >= 0 and its cap >= 1, got {balance}, {cap}")
    counts = np.asarray(counts, np.float64)
    weights = np.ones(len(counts))
    objects = counts[1:]
    n_max = objects.max() if len(objects) else 0.0
    with np.errstate(divide="ignore"):
        ratio = np.where(objects > 0, n_max / np.maximum(objects, 1.0), np.inf)
    weights[1:] = fg_weight * np.minimum(ratio**balance if balance else np.ones_like(ratio), cap)
    return weights


def seg_loss(logits: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | float) -> torch.Tensor:
    """Cross-entropy over the (N, C, H, W) logits with per-class ``weights`` (C,) (see :func:`class_weights`);
    a float weights every object class by it relative to background."""
    if isinstance(weights, torch.Tensor):
        weight = weights.to(device=logits.device, dtype=logits.dtype)
    else:
        weight = torch.full((logits.shape[1],), float(weights), device=logits.device, dtype=logits.dtype)
        weight[0] = 1.0
    return F.cross_entropy(logits, target, weight=weight)


@torch.no_grad()
def predict(model: SegNet, image: np.ndarray, device: str = "cpu") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel ``(class (H, W) int64, probability of that class (H, W) float32, foreground probability
    1 - p(background) (H, W) float32)`` of one (H, W, 3) uint8 image."""
    model.eval()
    prob = torch.softmax(model(normalize_image(image)[None].to(device)), dim=1)[0].cpu()
    p, cls = prob.max(dim=0)
    return cls.numpy().astype(np.int64), p.numpy().astype(np.float32), (1.0 - prob[0]).numpy().astype(np.float32)


def instances_from_classes(classes_map: np.ndarray, fg_prob: np.ndarray, min_area: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Connected components (8-connected) per class of a (H, W) class map -> ``(instance (H, W) uint16,
    class (K,) int64 into the network's classes, score (K,) float32 mean foreground probability)``."""
    instance = np.zeros(classes_map.shape, np.uint16)
    kinds: list[int] = []
    scores: list[float] = []
    for c in np.unique(classes_map):
        if c == 0:
            continue
        n, lab, stats, _ = cv2.connectedComponentsWithStats((classes_map == c).astype(np.uint8), connectivity=8)
        for k in range(1, n):
            if stats[k, cv2.CC_STAT_AREA] < min_area:
                continue
            pix = lab == k
            kinds.append(int(c))
            scores.append(float(fg_prob[pix].mean()))
            instance[pix] = len(kinds)
    return instance, np.array(kinds, np.int64), np.array(scores, np.float32)


@dataclass
class SegEvaluator:
    """Confusion matrix of predicted vs GT classes over pixels; IoU per class, foreground precision/recall."""

    classes: tuple[str, ...]

    def __post_init__(self) -> None:
        self.confusion = np.zeros((len(self.classes), len(self.classes)), np.int64)

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        k = len(self.classes)
        self.confusion += np.bincount(gt.ravel() * k + pred.ravel(), minlength=k * k).reshape(k, k)

    def result(self, groups: dict[str, list[str]] | None = None) -> dict[str, Any]:
        c = self.confusion
        tp = np.diag(c).astype(np.float64)
        gt_n, pred_n = c.sum(axis=1), c.sum(axis=0)
        iou = {}
        for i, name in enumerate(self.classes):
            union = gt_n[i] + pred_n[i] - tp[i]
            if gt_n[i] > 0:
                iou[name] = float(tp[i] / union) if union else float("nan")
        present = [v for k, v in iou.items() if k != "background"]
        out: dict[str, Any] = {"iou": iou, "miou_objects": float(np.mean(present)) if present else float("nan"),
                               "pixels": {n: int(gt_n[i]) for i, n in enumerate(self.classes) if gt_n[i]}}  # fmt: skip
        sets = {"foreground": [n for n in self.classes if n != "background"], **(groups or {})}
        out["foreground"] = {}
        for name, members in sets.items():
            idx = [i for i, n in enumerate(self.classes) if n in members]
            hit = float(c[np.ix_(idx, idx)].sum())  # a pixel of the set predicted as any class of the set
            g, p = float(gt_n[idx].sum()), float(pred_n[idx].sum())
            out["foreground"][name] = {"precision": hit / p if p else float("nan"),
                                       "recall": hit / g if g else float("nan"),
                                       "iou": hit / (g + p - hit) if g + p - hit else float("nan")}  # fmt: skip
        return out


def segment_store(model: SegNet, frames: str | Path, out: str | Path, splits: list[str], min_area: int,
                  mask_classes: list[str], gt_masks: str | Path | None = None, eval_split: str = "val",
                  groups: dict[str, list[str]] | None = None, device: str = "cpu",
                  shard_bytes: int = DEFAULT_SHARD_BYTES, progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Predict masks for every frame of ``splits`` into the MASKS store ``out`` (types index
    ``mask_classes``, the GT masks' table); measure ``eval_split`` against ``gt_masks``."""
    classes = model.config.classes
    to_mask_class = np.array([0, *[mask_classes.index(c) for c in classes[1:]]], np.uint8)
    fstore = StoreReader(frames, FRAMES)
    gstore = StoreReader(gt_masks, MASKS) if gt_masks is not None else None
    evaluator = SegEvaluator(classes)
    counts: dict[str, dict[str, int]] = {}
    with StoreWriter(out, MASKS, producer="segment", shard_bytes=shard_bytes,
                     attrs={"classes": list(mask_classes), "source": "learned", "network_classes": list(classes),
                            "min_area": min_area, "instances": "connected components per class"}) as store:  # fmt: skip
        for split in splits:
            fr = fstore.split(split)
            writer = store.split(split, fr.frame_ids, map_shape=fr.map_shape)
            gt = gstore.split(split) if gstore is not None and split == eval_split else None
            counts[split] = {}
            for i in track(range(len(fr)), f"segment {split}", enabled=progress):
                cls, _, fg_prob = predict(model, fr.map("left", i), device)
                instance, kinds, scores = instances_from_classes(cls, fg_prob, min_area)
                if gt is not None:
                    gt_cls = class_map(gt.map("instance", i), gt.ragged("instances", i, "type"), mask_classes, classes)
                    evaluator.add(cls, gt_cls)
                for k in kinds:
                    counts[split][classes[k]] = counts[split].get(classes[k], 0) + 1
                writer.write(i, instance=instance, probability=fg_prob,
                             instances={"type": to_mask_class[kinds], "label_index": np.full(len(kinds), -1, np.int32),
                                        "score": scores})  # fmt: skip
    result: dict[str, Any] = {"instances": counts}
    if gstore is not None and eval_split in splits:
        result.update(split=eval_split, **evaluator.result(groups))
    return result
