"""Small builders of label and result tables for the evaluation tests."""

from __future__ import annotations

import numpy as np

from pipeline.kitti.labels import Labels


def obj(
    type_: str = "Car", bbox: tuple[float, float, float, float] = (100, 100, 200, 200),
    box3d: tuple[float, ...] = (1.5, 1.6, 4.0, 0.0, 1.6, 20.0, 0.0), trunc: float = 0.0, occ: int = 0,
    alpha: float = 0.0, score: float | None = None,
) -> dict:  # fmt: skip
    """One object: ``box3d`` is (h, w, l, x, y, z, ry) in the rect camera frame."""
    return {
        "type": type_,
        "bbox": bbox,
        "box3d": box3d,
        "trunc": trunc,
        "occ": occ,
        "alpha": alpha,
        "score": score,
    }


def dontcare(bbox: tuple[float, float, float, float]) -> dict:
    """A DontCare region as KITTI writes it: no 3D box (dimensions -1, location -1000)."""
    return obj("DontCare", bbox, (-1, -1, -1, -1000, -1000, -1000, -10), trunc=-1, occ=-1, alpha=-10)


def table(objs: list[dict], det: bool = False) -> Labels:
    """A label table (``det=False``) or a result table with scores (``det=True``)."""
    n = len(objs)
    b3 = np.array([o["box3d"] for o in objs], np.float64).reshape(n, 7)
    return Labels(
        type=[o["type"] for o in objs], truncated=[o["trunc"] for o in objs],
        occluded=[o["occ"] for o in objs], alpha=[o["alpha"] for o in objs],
        bbox=np.array([o["bbox"] for o in objs], np.float64).reshape(n, 4), dimensions=b3[:, :3],
        location=b3[:, 3:6], rotation_y=b3[:, 6],
        score=np.array([o["score"] for o in objs], np.float64) if det else None,
    )  # fmt: skip


def as_det(o: dict, score: float, type_: str | None = None, **changes: object) -> dict:
    """A detection copying object ``o`` with a score (and optional field changes)."""
    d = dict(o, score=score, trunc=0.0, occ=0)
    if type_ is not None:
        d["type"] = type_
    d.update(changes)
    return d


def replicate(gt_objs: list[dict], det_objs: list[dict], n: int = 50) -> tuple[list[Labels], list[Labels]]:
    """The same frame ``n`` times: with >= 41 counted GT, equal scores give 41 equal thresholds, so
    every AP equals 100 x the precision at that score (when recall is full)."""
    return [table(gt_objs)] * n, [table(det_objs, det=True)] * n
