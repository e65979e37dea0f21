"""Detector input: per-frame clouds and GT boxes, PointRCNN's point sampling, augmentation, GT database.

A *sample* is a dict: ``points`` (N, 4) float32 rect-frame metres + the 4th channel (confidence),
``boxes`` (G, 7) float64 camera boxes of the group's classes, ``box_class`` (G,) int64 class index in
the group, ``plane`` (4,) ground plane ``a x + b y + c z + d = 0`` (rect frame), ``index`` (frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.classes import SIMILAR_TYPE
from pipeline.detector.config import AugmentConfig, DetectorNetConfig, PointSampling
from pipeline.geometry.boxes import points_in_boxes, wrap_angle
from pipeline.geometry.iou import box3d_overlap
from pipeline.kitti.labels import Labels, columns_to_labels
from pipeline.store import CLOUDS, FRAMES, StoreError, StoreReader

# PointRCNN's PC_AREA_SCOPE: x, y, z ranges in the rect camera frame (metres).
AREA_SCOPE = ((-40.0, 40.0), (-1.0, 3.0), (0.0, 70.4))


class DetectorInputError(ValueError):
    """A cloud or label the detector cannot use (names the frame and the store)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)


class EmptyScopeError(DetectorInputError):
    """A cloud with no point inside the detector's area scope: the frame gets no detections (the caller
    counts it) and is left out of training. Pickles, so it crosses a process pool unchanged."""


def in_scope(points: np.ndarray) -> np.ndarray:
    """(N, C) rect-frame points -> (N,) bool: inside :data:`AREA_SCOPE`."""
    ok = np.ones(len(points), bool)
    for k, (lo, hi) in enumerate(AREA_SCOPE):
        ok &= (points[:, k] >= lo) & (points[:, k] <= hi)
    return ok


def crop_to_scope(points: np.ndarray) -> np.ndarray:
    """(N, C) rect-frame points -> those inside :data:`AREA_SCOPE`."""
    return points[in_scope(points)]


def _by_rule(points: np.ndarray, num: int, rng: np.random.Generator, sampling: PointSampling) -> np.ndarray:
    """``num`` <= len(points) distinct indices into ``points`` by ``sampling.rule`` (not shuffled)."""
    far = np.flatnonzero(points[:, 2] >= sampling.far_depth)
    near = np.flatnonzero(points[:, 2] < sampling.far_depth)
    if sampling.rule == "half_far":
        n_near = min(len(near), num - min(len(far), num // 2))
        return np.concatenate([rng.choice(far, num - n_near, replace=False), rng.choice(near, n_near, replace=False)])
    if len(far) > num:
        return rng.choice(len(points), num, replace=False)
    return np.concatenate([far, rng.choice(near, num - len(far), replace=False)])


def sample_points(points: np.ndarray, num: int, rng: np.random.Generator, sampling: PointSampling,
                  kind: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """The input sampling to exactly ``num`` points (indices into ``points``, (M, >=3), rect frame, m).

    More points: by ``sampling.rule`` (:class:`PointSampling`), each side drawn without replacement;
    under ``pointrcnn``, when the far points alone exceed ``num`` (dense pseudo-LiDAR), a plain random
    choice without replacement (OpenPCDet's fallback). With ``sampling.foreground_share`` > 0, ``kind``
    ((M,), 0 = foreground, 1 = ground, the clouds store's) splits the points first: up to that share of
    ``num`` from the foreground by the rule, the rest from the ground at random, the side with too few
    filled from the other. Fewer: all points plus extra duplicates drawn from the index list. The result
    is shuffled. An empty cloud is an error for the caller.
    """
    n = len(points)
    if n == 0:
        raise ValueError("cannot sample points from an empty cloud")
    if n >= num and sampling.foreground_share > 0:
        if kind is None or len(kind) != n:
            raise ValueError(f"detector foreground_share needs each point's kind: got {None if kind is None else len(kind)} "
                             f"kinds for {n} points")  # fmt: skip
        fg, ground = np.flatnonzero(kind == 0), np.flatnonzero(kind != 0)
        n_ground = min(len(ground), num - min(len(fg), round(sampling.foreground_share * num)))
        choice = np.concatenate([fg[_by_rule(points[fg], num - n_ground, rng, sampling)],
                                 rng.choice(ground, n_ground, replace=False)])  # fmt: skip
    elif n >= num:
        choice = _by_rule(points, num, rng, sampling)
    else:
        extra = rng.choice(n, num - n, replace=num - n > n)
        choice = np.concatenate([np.arange(n), extra])
    return rng.permutation(choice)


def labels_to_targets(labels: Labels, classes: tuple[str, ...], train: bool) -> tuple[np.ndarray, np.ndarray]:
    """GT boxes (G, 7) and class indices (G,) of the group's ``classes``; in training, similar types
    (Van as Car, Person_sitting as Pedestrian) are included as PointRCNN does."""
    names = [SIMILAR_TYPE.get(t, t) if train else t for t in labels.type]
    keep = np.array([n in classes for n in names], bool)
    cls = np.array([classes.index(n) for n, k in zip(names, keep) if k], np.int64)
    return labels.boxes()[keep], cls


@dataclass
class CloudSet:
    """Clouds of one split (clouds store) with the group's GT from the frames store.

    With ``cache_bytes`` > 0 each frame is read from the stores once and kept in memory, its arrays
    read-only, until the kept arrays reach ``cache_bytes``; later frames are read on every access
    (training reads every frame once per epoch; a frame's zarr reads cost more than its augmentation).
    """

    clouds_path: str | Path
    frames_path: str | Path
    split: str
    classes: tuple[str, ...]
    train: bool
    cache_bytes: int = 0

    def __post_init__(self) -> None:
        self._cache: dict[int, dict[str, Any]] = {}
        self.cached_bytes = 0
        self._clouds = StoreReader(self.clouds_path, CLOUDS).split(self.split)
        frames = StoreReader(self.frames_path, FRAMES).split(self.split)
        self.frame_ids = self._clouds.frame_ids
        if frames.frame_ids != self.frame_ids:
            raise StoreError(f"{self.clouds_path}: split {self.split!r} frames differ from {self.frames_path}")
        self._frames = frames
        self.has_labels = frames.has("labels")

    def __len__(self) -> int:
        return len(self.frame_ids)

    def labels(self, i: int) -> Labels:
        if not self.has_labels:
            return Labels()
        return columns_to_labels(self._frames.ragged("labels", i, "values"), self._frames.ragged("labels", i, "type"))

    def __getitem__(self, i: int) -> dict[str, Any]:
        if i in self._cache:
            return dict(self._cache[i])
        sample = self._read(i)
        size = sum(v.nbytes for v in sample.values() if isinstance(v, np.ndarray))
        if self.cached_bytes + size <= self.cache_bytes:
            for v in sample.values():
                if isinstance(v, np.ndarray):
                    v.flags.writeable = False
            self._cache[i] = sample
            self.cached_bytes += size
            return dict(sample)
        return sample

    def _read(self, i: int) -> dict[str, Any]:
        pts = np.asarray(self._clouds.ragged("points", i, "values"), np.float32)
        if pts.ndim != 2 or pts.shape[1] != 4:
            raise DetectorInputError(
                f"frame {self.frame_ids[i]} of {self.clouds_path} ({self.split}): points must be (M, 4) "
                f"x, y, z, confidence; got {pts.shape}"
            )
        kind = np.asarray(self._clouds.ragged("points", i, "kind"), np.uint8)
        boxes, cls = labels_to_targets(self.labels(i), self.classes, self.train)
        return {"points": pts, "kind": kind, "boxes": boxes, "box_class": cls,
                "plane": np.asarray(self._clouds.frame("plane", i)), "index": i}  # fmt: skip


def check_confidence(points: np.ndarray, frame: str, source: str) -> None:
    """A model trained with the confidence channel needs a real one: values in [0, 1], not all equal
    to one constant (a cloud written without confidence has its 4th channel constant)."""
    c = points[:, 3]
    if len(c) and (not np.all(np.isfinite(c)) or c.min() < 0 or c.max() > 1):
        raise DetectorInputError(f"frame {frame} of {source}: the confidence channel is outside [0, 1]")


# ---------------------------------------------------------------------------------------------------
# GT sampling database and augmentation
# ---------------------------------------------------------------------------------------------------


@dataclass
class GTDatabase:
    """Points of every GT object of the train split (in the rect frame, where they were seen)."""

    boxes: np.ndarray  # (D, 7)
    box_class: np.ndarray  # (D,)
    points: list[np.ndarray]  # D arrays (M_d, 4)
    sizes: np.ndarray = field(init=False)  # (D,) points per object

    def __post_init__(self) -> None:
        self.sizes = np.array([len(p) for p in self.points], np.int64)

    @classmethod
    def build(cls, dataset: CloudSet, min_points: int = 5) -> GTDatabase:
        boxes, classes, points = [], [], []
        for i in range(len(dataset)):
            s = dataset[i]
            if len(s["boxes"]) == 0:
                continue
            inside = points_in_boxes(s["points"][:, :3], s["boxes"])
            for g in range(len(s["boxes"])):
                p = s["points"][inside[:, g]]
                if len(p) >= min_points:
                    boxes.append(s["boxes"][g])
                    classes.append(int(s["box_class"][g]))
                    points.append(p)
        return cls(np.array(boxes, np.float64).reshape(-1, 7), np.array(classes, np.int64), points)

    def __len__(self) -> int:
        return len(self.points)


def _plane_height(plane: np.ndarray, x: float, z: float) -> float | None:
    a, b, c, d = (float(v) for v in plane)
    if not np.isfinite([a, b, c, d]).all() or abs(b) < 1e-6:
        return None
    return (-d - a * x - c * z) / b


def _near_bev(x: np.ndarray, z: np.ndarray, box: np.ndarray, reach: float) -> np.ndarray:
    """(M,) x, z rect-frame metres -> (M,) bool: within ``reach`` m of ``box``'s centre along x and z
    (a conservative pre-filter: every point of a box's footprint is within half its diagonal)."""
    return (np.abs(x - box[3]) <= reach) & (np.abs(z - box[5]) <= reach)


def _half_diagonal(boxes: np.ndarray) -> np.ndarray:
    """(..., 7) camera boxes -> (...,) half the diagonal of the BEV footprint (m), with 1 mm to spare."""
    return 0.5 * np.hypot(boxes[..., 1], boxes[..., 2]) + 1e-3


def gt_sample(sample: dict[str, Any], db: GTDatabase, cfg: AugmentConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Paste extra database objects into the frame (PointRCNN's ``gt_aug``): each keeps its x, z and is
    put on the frame's ground plane; it must not collide (3D IoU 0 with every box grown by 0.5 m in w
    and l); the frame's points inside the new box (2 m taller) are removed.

    Boxes whose footprints cannot touch (centres further apart than their half diagonals) skip the IoU,
    and only points near a new box are tested against it: the result is that of testing all of them."""
    if len(db) == 0:
        return sample
    n_extra = int(rng.integers(cfg.gt_sample_range[0], cfg.gt_sample_range[1]))
    hard = np.flatnonzero(db.sizes <= cfg.hard_max_points)
    easy = np.flatnonzero(db.sizes > cfg.hard_max_points)
    grown = np.array(sample["boxes"], np.float64).reshape(-1, 7).copy()
    grown[:, 1:3] += 0.5
    boxes, cls, pts = list(sample["boxes"]), list(sample["box_class"]), sample["points"]
    kind = sample.get("kind")
    px, pz = pts[:, 0], pts[:, 2]
    removed = np.zeros(len(pts), bool)
    added: list[np.ndarray] = []
    for _ in range(cfg.gt_sample_tries):
        if len(added) >= n_extra:
            break
        pool = hard if (len(hard) and (rng.random() < cfg.hard_fraction or not len(easy))) else easy
        d = int(pool[rng.integers(len(pool))])
        box = db.boxes[d].copy()
        y = _plane_height(sample["plane"], box[3], box[5])
        if y is None:
            y = box[4]
        move = box[4] - y
        box[4] = y
        if not (AREA_SCOPE[0][0] <= box[3] <= AREA_SCOPE[0][1] and AREA_SCOPE[2][0] <= box[5] <= AREA_SCOPE[2][1]):
            continue
        cand = box.copy()
        cand[1:3] += 0.5
        if len(grown):
            gap = np.hypot(grown[:, 3] - cand[3], grown[:, 5] - cand[5])
            near = gap <= _half_diagonal(grown) + _half_diagonal(cand)
            if near.any() and np.any(box3d_overlap(cand[None], grown[near]) > 0):
                continue
        obj = db.points[d].copy()
        obj[:, 1] -= move
        tall = box.copy()
        tall[0] += 2.0
        idx = np.flatnonzero(_near_bev(px, pz, tall, float(_half_diagonal(tall))))
        removed[idx[points_in_boxes(pts[idx, :3], tall[None])[:, 0]]] = True
        added.append(obj)
        boxes.append(box)
        grown = np.vstack([grown, cand[None]])
        cls.append(int(db.box_class[d]))
    if not added:
        return sample
    keep = ~removed
    out = dict(sample)
    out["points"] = np.concatenate([pts[keep], *added]).astype(np.float32)
    if kind is not None:  # a pasted object's points are foreground
        out["kind"] = np.concatenate([kind[keep], np.zeros(sum(len(a) for a in added), np.uint8)])
    out["boxes"] = np.array(boxes, np.float64).reshape(-1, 7)
    out["box_class"] = np.array(cls, np.int64)
    return out


def global_augment(sample: dict[str, Any], cfg: AugmentConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Rotation about the camera y axis in [-rotation, rotation], scaling in ``cfg.scale`` and a
    horizontal flip (x -> -x, ry -> pi - ry) with probability 0.5, applied to points and boxes."""
    pts = sample["points"].copy()
    boxes = sample["boxes"].copy().reshape(-1, 7)
    angle = rng.uniform(-cfg.rotation, cfg.rotation)
    c, s = np.cos(angle), np.sin(angle)
    # rotation about y by ``angle`` (object heading ry -> ry + angle): x' = x c + z s, z' = -x s + z c
    for arr in (pts, boxes[:, 3:6]):
        x, z = arr[:, 0].copy(), arr[:, 2].copy()
        arr[:, 0] = x * c + z * s
        arr[:, 2] = -x * s + z * c
    boxes[:, 6] = boxes[:, 6] + angle
    k = rng.uniform(*cfg.scale)
    pts[:, :3] *= k
    boxes[:, :6] *= k
    if cfg.flip and rng.random() < 0.5:
        pts[:, 0] = -pts[:, 0]
        boxes[:, 3] = -boxes[:, 3]
        boxes[:, 6] = np.pi - boxes[:, 6]
    boxes[:, 6] = wrap_angle(boxes[:, 6])
    out = dict(sample)
    out["points"], out["boxes"] = pts.astype(np.float32), boxes
    return out


def prepare_input(points: np.ndarray, num_points: int, use_confidence: bool, rng: np.random.Generator,
                  sampling: PointSampling, kind: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Crop to the area scope and sample ``num_points`` (:func:`sample_points`; ``kind`` (M,) the points'
    foreground / ground kinds, needed by ``sampling.foreground_share``).

    Returns the sampled points (num_points, 4) float32 and the network input (num_points, 3 [+ 1])
    float32: xyz, and with ``use_confidence`` the 4th channel shifted by -0.5 (as PointRCNN feeds its
    intensity channel). No point inside the scope is an :class:`EmptyScopeError` for the caller to count
    (detection) or name the frame.
    """
    ok = in_scope(points)
    p = points[ok]
    if len(p) == 0:
        raise EmptyScopeError("no point inside the detector's area scope")
    k = None if kind is None else np.asarray(kind)[ok]
    raw = np.ascontiguousarray(p[sample_points(p, num_points, rng, sampling, k)], np.float32)
    if use_confidence:
        return raw, np.column_stack([raw[:, :3], raw[:, 3] - 0.5]).astype(np.float32)
    return raw, np.ascontiguousarray(raw[:, :3], np.float32)


def channel_kind(path: str | Path) -> str:
    """What the clouds' 4th channel holds: ``confidence`` (clouds from a disparity map: the network's
    confidence, 1 for completed GT depth, SGBM's match flag) or ``lidar:<channel>``."""
    attrs = StoreReader(path, CLOUDS).attrs
    source = attrs.get("source", "stereo")
    return f"{source}:{attrs.get('lidar_channel')}" if source == "lidar" else "confidence"


def check_channel(model_kind: str, use_confidence: bool, path: str | Path) -> None:
    """A model that reads the confidence channel must get clouds with the channel it was trained on."""
    kind = channel_kind(path)
    if use_confidence and kind != model_kind:
        raise DetectorInputError(
            f"{path}: the detector was trained with the 4th point channel as {model_kind!r} "
            f"(detector.use_confidence=true) but these clouds carry {kind!r}; retrain the detector on these "
            "clouds or use a model with detector.use_confidence=false"
        )


class TrainingAugment:
    """The ``augment`` hook of the training loop: GT sampling, global augmentation, input sampling."""

    def __init__(self, net: DetectorNetConfig, aug: AugmentConfig, db: GTDatabase | None,
                 sampling: PointSampling) -> None:  # fmt: skip
        self.net, self.aug, self.db, self.sampling = net, aug, db, sampling

    def __call__(self, sample: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        s = sample
        if self.db is not None and self.aug.gt_sampling:
            s = gt_sample(s, self.db, self.aug, rng)
        s = global_augment(s, self.aug, rng)
        raw, inp = prepare_input(s["points"], self.net.num_points, self.net.use_confidence, rng, self.sampling,
                                 s.get("kind"))  # fmt: skip
        return {"input": inp, "raw": raw, "boxes": s["boxes"], "box_class": s["box_class"]}
