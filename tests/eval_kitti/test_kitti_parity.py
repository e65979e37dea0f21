"""The fast evaluator against a literal, object-by-object transcription of the devkit's loops."""

from __future__ import annotations

import numpy as np
import pytest
from kitti_devkit_literal import evaluate_literal
from kitti_eval_builders import as_det, dontcare, obj, table

from pipeline.eval.kitti import DIFFICULTIES, MIN_OVERLAP, evaluate

TYPES = ["Car", "Car", "Van", "Pedestrian", "Person_sitting", "Cyclist", "Truck"]


def tricky_frame(rng: np.random.Generator) -> tuple[list[dict], list[dict]]:
    """Objects near every limit: heights around 25 / 40 px, boundary truncations, ties in score,
    duplicates, other-class and small detections, detections in DontCare regions."""
    gt, det = [], []
    for _ in range(rng.integers(0, 9)):
        kind = str(rng.choice(TYPES))
        u, v = rng.uniform(0, 1000), rng.uniform(100, 200)
        h_px = float(rng.choice([20.0, 24.5, 25.0, 30.0, 39.5, 40.0, 60.0, 100.0, 150.0]))
        b3 = (1.6, float(rng.uniform(0.5, 2)), float(rng.uniform(0.8, 4.5)), float(rng.uniform(-8, 8)),
              float(rng.uniform(1.4, 1.8)), float(rng.uniform(10, 30)), float(rng.uniform(-3.1, 3.1)))  # fmt: skip
        o = obj(kind, (u, v, u + h_px * rng.uniform(0.5, 2), v + h_px), b3,
                trunc=float(rng.choice([0.0, 0.0, 0.0, 0.15, 0.3, 0.5, 0.6])), occ=int(rng.choice([0, 0, 0, 1, 2, 3])),
                alpha=float(rng.uniform(-3, 3)))  # fmt: skip
        gt.append(o)
        for _ in range(rng.choice([0, 1, 1, 1, 2])):  # missed, found, or found twice
            jitter = rng.normal(0, 0.05 * h_px, 4)
            b3n = tuple(np.array(b3) + rng.normal(0, [0.05, 0.05, 0.1, 0.15, 0.05, 0.15, 0.1]))
            cls = kind if rng.random() < 0.8 else str(rng.choice(["Car", "Pedestrian", "Cyclist"]))
            if cls not in ("Car", "Pedestrian", "Cyclist"):
                cls = "Car"
            det.append(as_det(o, float(np.round(rng.uniform(0, 1), 1)), cls,
                              bbox=tuple(np.array(o["bbox"]) + jitter), box3d=b3n,
                              alpha=o["alpha"] + float(rng.normal(0, 0.5))))  # fmt: skip
    if rng.random() < 0.5:
        u = rng.uniform(0, 1000)
        gt.append(dontcare((u, 120, u + 120, 220)))
        det.append(as_det(obj("Car", (u + 10, 130, u + 90, 210)), float(np.round(rng.uniform(0, 1), 1))))
    for _ in range(rng.integers(0, 3)):  # false positives
        u, v, h = rng.uniform(0, 1000), rng.uniform(100, 200), rng.uniform(15, 80)
        b3 = (1.6, 1.6, 3.9, float(rng.uniform(-8, 8)), 1.6, float(rng.uniform(10, 30)), 0.3)
        det.append(as_det(obj(str(rng.choice(["Car", "Pedestrian", "Cyclist"])), (u, v, u + h, v + h), b3),
                          float(np.round(rng.uniform(0, 1), 1))))  # fmt: skip
    return gt, det


@pytest.fixture(scope="module")
def tricky_set() -> tuple[list, list, dict]:
    rng = np.random.default_rng(7)
    frames = [tricky_frame(rng) for _ in range(100)]
    gt = [table(g) for g, _ in frames]
    det = [table(d, det=True) for _, d in frames]
    return gt, det, evaluate(gt, det, curves=True)


@pytest.mark.parametrize("cls", ["Car", "Pedestrian", "Cyclist"])
def test_curves_match_the_literal_devkit(tricky_set, cls):
    gt, det, result = tricky_set
    checked = 0
    for setting, per_metric in MIN_OVERLAP.items():
        for metric in ("bbox", "bev", "3d"):
            for d, diff in enumerate(DIFFICULTIES):
                prec, aos = evaluate_literal(gt, det, cls, d, metric, per_metric[metric][cls])
                fast = result["curves"][cls][setting]
                np.testing.assert_allclose(
                    fast[metric][diff], prec, atol=1e-12, err_msg=f"{setting} {metric} {diff}"
                )
                if metric == "bbox":
                    np.testing.assert_allclose(fast["aos"][diff], aos, atol=1e-12)
                checked += 0.0 < result["ap"][cls][setting][metric]["R40"][diff] < 100.0
    assert checked >= 6  # the set is not trivial: most APs lie strictly between 0 and 100
