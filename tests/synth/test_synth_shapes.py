"""Object models: exact part extents, tight label boxes, KITTI-like dimensions; config validation."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.synth import shapes
from pipeline.synth.config import SynthConfig
from pipeline.synth.primitives import KIND_BOX, KIND_CYLINDER, KIND_ELLIPSOID, N_MAT


def _surface_samples(part: shapes.Part, n: int = 20000) -> np.ndarray:
    """Points on the part's surface (object frame), for checking extents by brute force."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    h = part.half
    if part.kind == KIND_ELLIPSOID:
        local = u * h
    elif part.kind == KIND_BOX:
        local = u / np.abs(u).max(axis=1, keepdims=True) * h
    else:  # rim circles of both caps (the extremes of a cylinder lie there)
        ang = rng.uniform(0, 2 * np.pi, n)
        local = np.column_stack([np.cos(ang) * h[0], np.sin(ang) * h[1], np.sign(u[:, 2]) * h[2]])
    return local @ part.rot.T + part.centre


@pytest.mark.parametrize("kind", [KIND_BOX, KIND_ELLIPSOID, KIND_CYLINDER])
def test_part_extent_is_exact(kind: int) -> None:
    rng = np.random.default_rng(kind)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    part = shapes.Part(kind, q, np.array([0.3, 1.0, -0.2]), np.array([0.2, 0.5, 0.9]), 0, np.zeros(N_MAT))
    lo, hi = shapes.part_extent(part)
    pts = _surface_samples(part)
    assert np.all(pts >= lo - 1e-9) and np.all(pts <= hi + 1e-9)
    np.testing.assert_allclose(pts.min(0), lo, atol=0.01)
    np.testing.assert_allclose(pts.max(0), hi, atol=0.01)


@pytest.mark.parametrize(
    "builder, ranges",
    [
        (shapes.car, ((1.3, 1.9), (1.4, 2.0), (3.0, 5.0))),
        (shapes.van, ((1.8, 2.6), (1.6, 2.2), (4.2, 6.0))),
        (shapes.truck, ((2.8, 3.7), (2.2, 2.7), (6.4, 11.1))),
        (shapes.pedestrian, ((1.4, 2.0), (0.3, 0.9), (0.2, 1.3))),
        (shapes.cyclist, ((1.4, 2.0), (0.4, 0.8), (1.4, 2.1))),
    ],
)
def test_models_have_tight_kitti_like_boxes(builder, ranges) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(5)
    for _ in range(10):
        parts, dims = shapes.normalise(builder(rng))
        for value, (lo, hi) in zip(dims, ranges):
            assert lo <= value <= hi, (builder.__name__, dims)
        ext = [shapes.part_extent(p) for p in parts]
        lo3, hi3 = np.min([e[0] for e in ext], 0), np.max([e[1] for e in ext], 0)
        h, w, length = dims
        # the box touches the parts on all six faces: bottom on the ground, centred in a and b
        np.testing.assert_allclose(lo3, [-length / 2, 0, -w / 2], atol=1e-9)
        np.testing.assert_allclose(hi3, [length / 2, h, w / 2], atol=1e-9)


def test_cyclist_has_rider_and_bicycle_parts() -> None:
    sems = {p.sem for p in shapes.cyclist(np.random.default_rng(0))}
    assert sems == {shapes.SEM_RIDER, shapes.SEM_BICYCLE}


@pytest.mark.parametrize(
    "kwargs",
    [{"scale": 0.0}, {"n_train": -1}, {"cars_min": 5, "cars_max": 2}, {"min_distance": 80.0},
     {"visible_partly": 0.95, "visible_full": 0.9}, {"lidar_dropout": 1.0}, {"seed": 1.5j}],
)  # fmt: skip
def test_config_rejects_bad_values(kwargs) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="SynthConfig"):
        SynthConfig(**kwargs)
