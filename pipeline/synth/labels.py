"""KITTI labels of a rendered frame, computed from the render's visibility, and KITTI difficulty.

For each labelled scene object in front of the camera:

* **silhouette** -- the object rendered alone (every ray through its parts, occluders ignored) on a
  canvas extending ``margin`` pixels beyond the image: ``area_all`` pixels, ``area_in`` of them inside
  the image. Objects with ``area_in == 0`` are not in the image and get no label.
* **truncated** = ``1 - area_in / area_all`` (KITTI: the fraction of the object outside the image,
  "computed by backprojecting a car/pedestrian model into the image plane").
* **visible fraction** = pixels of the object in the left instance map / ``area_in``; occlusion level
  0 if >= ``visible_full``, 1 if >= ``visible_partly``, else 2. Objects with no visible pixel get no
  label.
* **2D box** -- the bounding box of the silhouette inside the image: the full (amodal) extent of the
  object, occluded parts included, clipped to the image; this is what KITTI's boxes are (projected
  models, clipped). Pixel *centres* are at integer coordinates, so a silhouette spanning columns
  ``u0..u1`` gives ``left = u0 - 0.5``, ``right = u1 + 0.5``, clipped to ``[0, W - 1]``.
* **DontCare** -- objects too far (``z > label_max_distance``), too small (box height
  ``< min_height_px * scale``) or too hidden (visible fraction ``< min_visible_fraction``) are written
  as KITTI DontCare regions (their 2D box, every other field -1 / -10 / -1000).

Difficulty on scaled data: boxes are true to the rendered image, so a frame rendered at ``scale``
0.5 has boxes half as tall as at full size. :func:`difficulty` takes ``scale`` and multiplies KITTI's
height thresholds (40 / 25 px) by it, so a level means the same objects at any resolution; pass
``scale=1`` to apply KITTI's thresholds literally to the rendered pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.boxes import alpha_from_ry
from pipeline.kitti.labels import Labels
from pipeline.synth.config import SynthConfig
from pipeline.synth.raycast import PinholeCamera, silhouettes
from pipeline.synth.scene import Scene

# KITTI's difficulty definitions (devkit): min box height (px), max occlusion level, max truncation.
DIFFICULTIES = {"easy": (40.0, 0, 0.15), "moderate": (25.0, 1, 0.30), "hard": (25.0, 2, 0.50)}


@dataclass
class LabelInfo:
    """Per label row: ``object_id`` (scene-object id), ``visible`` fraction, ``visible_bbox`` (4,) box of
    the visible pixels (left, top, right, bottom; -1 when none)."""

    object_id: np.ndarray
    visible: np.ndarray
    visible_bbox: np.ndarray


def visible_pixels(instance: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel count (M,) and bounding box (M, 4) ``(left, top, right, bottom)`` pixel centres (-1 if none)
    of each id of ``ids`` in an (H, W) instance map."""
    counts = np.zeros(len(ids), np.int64)
    boxes = np.full((len(ids), 4), -1.0)
    v, u = np.nonzero(instance)
    values = instance[v, u]
    for m, oid in enumerate(ids):
        sel = values == oid
        if sel.any():
            counts[m] = int(sel.sum())
            boxes[m] = (u[sel].min(), v[sel].min(), u[sel].max(), v[sel].max())
    return counts, boxes


def occlusion_level(visible: np.ndarray, config: SynthConfig) -> np.ndarray:
    """KITTI occlusion level (N,) int8 from the visible fraction: 0 fully visible, 1 partly, 2 largely."""
    return np.where(visible >= config.visible_full, 0, np.where(visible >= config.visible_partly, 1, 2)).astype(
        np.int8
    )


def make_labels(
    scene: Scene, cam: PinholeCamera, instance: np.ndarray, config: SynthConfig
) -> tuple[Labels, LabelInfo]:
    """KITTI labels of the left view (see the module docstring); DontCare rows come last."""
    objects = [o for o in scene.objects if o.labelled]
    ids = np.array([o.id for o in objects], np.int64)
    margin = int(max(cam.width, cam.height))
    area_all, area_in, sil_box = silhouettes(scene.prims, cam, ids, margin)
    n_vis, vis_box = visible_pixels(instance, ids)
    rows: list[dict] = []
    dontcare: list[dict] = []
    for m, obj in enumerate(objects):
        if area_in[m] == 0 or n_vis[m] == 0:
            continue
        visible = n_vis[m] / area_in[m]
        left, top, right, bottom = sil_box[m]
        bbox = np.array([max(left - 0.5, 0), max(top - 0.5, 0), min(right + 0.5, cam.width - 1),
                         min(bottom + 0.5, cam.height - 1)])  # fmt: skip
        row = {"id": obj.id, "visible": visible, "vbox": vis_box[m], "bbox": bbox}
        too_far = obj.box[5] > config.label_max_distance
        too_small = bbox[3] - bbox[1] < config.min_height_px * config.scale
        if too_far or too_small or visible < config.min_visible_fraction:
            dontcare.append(row)
            continue
        h, w, length, x, y, z, ry = obj.box
        row.update(type=obj.cls, truncated=1.0 - area_in[m] / area_all[m], dims=(h, w, length), loc=(x, y, z),
                   ry=ry)  # fmt: skip
        rows.append(row)
    n = len(rows)
    all_rows = rows + dontcare
    types = [r["type"] for r in rows] + ["DontCare"] * len(dontcare)
    visible = np.array([r["visible"] for r in rows], np.float64)
    ry = np.array([r["ry"] for r in rows], np.float64)
    loc = np.array([r["loc"] for r in rows], np.float64).reshape(n, 3)
    labels = Labels(
        type=np.array(types, dtype="<U16"),
        truncated=np.concatenate([[r["truncated"] for r in rows], -np.ones(len(dontcare))]),
        occluded=np.concatenate([occlusion_level(visible, config), -np.ones(len(dontcare))]),
        alpha=np.concatenate([alpha_from_ry(ry, loc[:, 0], loc[:, 2]), np.full(len(dontcare), -10.0)]),
        bbox=np.array([r["bbox"] for r in all_rows], np.float64).reshape(-1, 4),
        dimensions=np.concatenate([np.array([r["dims"] for r in rows]).reshape(n, 3), -np.ones((len(dontcare), 3))]),
        location=np.concatenate([loc, np.full((len(dontcare), 3), -1000.0)]),
        rotation_y=np.concatenate([ry, np.full(len(dontcare), -10.0)]),
    )  # fmt: skip
    info = LabelInfo(
        object_id=np.array([r["id"] for r in all_rows], np.int64),
        visible=np.array([r["visible"] for r in all_rows], np.float64),
        visible_bbox=np.array([r["vbox"] for r in all_rows], np.float64).reshape(-1, 4),
    )
    return labels, info


def difficulty(labels: Labels, scale: float = 1.0) -> np.ndarray:
    """KITTI difficulty (N,) int8 of each label: 0 easy, 1 moderate, 2 hard, -1 none (or DontCare).

    The level is the easiest whose criteria hold; as in KITTI's evaluation a moderate result counts
    easy objects too (cumulative levels). Height thresholds are multiplied by ``scale`` (see the
    module docstring).
    """
    height = labels.bbox[:, 3] - labels.bbox[:, 1]
    level = np.full(len(labels), -1, np.int8)
    for code, (min_h, max_occ, max_trunc) in reversed(list(enumerate(DIFFICULTIES.values()))):
        ok = (height >= min_h * scale) & (labels.occluded <= max_occ) & (labels.truncated <= max_trunc)
        level[ok] = code
    level[(labels.type == "DontCare") | (labels.occluded < 0)] = -1
    return level
