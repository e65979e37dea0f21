"""Rotated BEV / 3D overlap and 2D box overlap: hand-computed cases, an independent clipper, sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.geometry import iou
from pipeline.geometry.boxes import bev_corners


def box(l: float = 4.0, w: float = 2.0, x: float = 0.0, z: float = 10.0, ry: float = 0.0,
        h: float = 1.5, y: float = 1.6) -> list[float]:  # fmt: skip
    return [h, w, l, x, y, z, ry]


def bev(a: list[float], b: list[float], criterion: iou.Criterion = "union") -> float:
    return float(iou.bev_overlap(np.array([a]), np.array([b]), criterion)[0, 0])


# ---- independent geometry: convex hull of the candidate vertices, and area by sampling ----


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z component of the cross product of 2D vectors (broadcasting)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _inside(p: np.ndarray, poly: np.ndarray, eps: float = 1e-9) -> bool:
    """Point in convex polygon, any winding (all edge cross products of one sign)."""
    s = [_cross(poly[(k + 1) % len(poly)] - poly[k], p - poly[k]) for k in range(len(poly))]
    return all(v >= -eps for v in s) or all(v <= eps for v in s)


def _segment_hits(p: np.ndarray, q: np.ndarray) -> list[np.ndarray]:
    out = []
    for i in range(len(p)):
        a0, a1 = p[i], p[(i + 1) % len(p)]
        for j in range(len(q)):
            b0, b1 = q[j], q[(j + 1) % len(q)]
            d = _cross(a1 - a0, b1 - b0)
            if abs(d) < 1e-15:
                continue
            t = _cross(b0 - a0, b1 - b0) / d
            u = _cross(b0 - a0, a1 - a0) / d
            if -1e-12 <= t <= 1 + 1e-12 and -1e-12 <= u <= 1 + 1e-12:
                out.append(a0 + t * (a1 - a0))
    return out


def hull_intersection_area(p: np.ndarray, q: np.ndarray) -> float:
    """Intersection area of convex polygons as the hull of (vertices inside the other) + (edge crossings)."""
    pts = [v for v in p if _inside(v, q)] + [v for v in q if _inside(v, p)] + _segment_hits(p, q)
    if len(pts) < 3:
        return 0.0
    c = np.mean(pts, axis=0)
    pts = sorted(pts, key=lambda v: math.atan2(v[1] - c[1], v[0] - c[0]))
    area = 0.0
    for k in range(len(pts)):
        area += pts[k][0] * pts[(k + 1) % len(pts)][1] - pts[(k + 1) % len(pts)][0] * pts[k][1]
    return abs(area) / 2


def sampled_intersection_area(p: np.ndarray, q: np.ndarray, n: int = 250) -> float:
    lo = np.minimum(p.min(0), q.min(0))
    hi = np.maximum(p.max(0), q.max(0))
    xs = lo[0] + (np.arange(n) + 0.5) / n * (hi[0] - lo[0])
    zs = lo[1] + (np.arange(n) + 0.5) / n * (hi[1] - lo[1])
    gx, gz = np.meshgrid(xs, zs)
    pts = np.stack([gx.ravel(), gz.ravel()], 1)

    def inside(poly: np.ndarray) -> np.ndarray:
        s = np.stack([_cross(poly[(k + 1) % 4] - poly[k], pts - poly[k]) for k in range(4)], 1)
        return np.all(s >= 0, 1) | np.all(s <= 0, 1)

    return float(np.count_nonzero(inside(p) & inside(q)) * (hi - lo).prod() / n**2)


# ---- hand-computed cases ----


def test_half_overlapping_boxes_give_one_third():
    assert bev(box(x=0.0), box(x=2.0)) == pytest.approx(1 / 3, abs=1e-12)  # l = 4 shifted by l/2
    assert bev(box(z=10.0), box(z=11.0)) == pytest.approx(1 / 3, abs=1e-12)  # w = 2 shifted by w/2
    # the same pair rotated together about any angle
    for ry in (0.3, 1.0, -2.2):
        a, b = box(ry=ry), box(x=2 * math.cos(ry), z=10 - 2 * math.sin(ry), ry=ry)
        assert bev(a, b) == pytest.approx(1 / 3, abs=1e-12)


def test_identical_boxes_give_one():
    for ry in (0.0, 0.7, math.pi / 2, -3.0):
        assert bev(box(ry=ry), box(ry=ry)) == pytest.approx(1.0, abs=1e-12)
        b = np.array([box(ry=ry)])
        assert iou.box3d_overlap(b, b)[0, 0] == pytest.approx(1.0, abs=1e-12)


def test_square_rotated_by_90_degrees_is_itself():
    assert bev(box(l=3, w=3), box(l=3, w=3, ry=math.pi / 2)) == pytest.approx(1.0, abs=1e-12)
    assert bev(box(l=4, w=2), box(l=2, w=4, ry=math.pi / 2)) == pytest.approx(1.0, abs=1e-12)
    assert bev(box(ry=0.4), box(ry=0.4 + math.pi)) == pytest.approx(1.0, abs=1e-12)


def test_nested_boxes():
    big, small = box(l=4, w=4), box(l=2, w=1, x=0.5, z=10.5, ry=0.3)
    assert bev(big, small) == pytest.approx(2 / 16, abs=1e-12)
    assert bev(small, big, "a") == pytest.approx(1.0, abs=1e-12)  # all of the small box is inside
    assert bev(big, small, "a") == pytest.approx(2 / 16, abs=1e-12)


def test_touching_and_disjoint_boxes_give_zero():
    assert bev(box(x=0.0), box(x=4.0)) == 0.0  # share an edge
    assert bev(box(x=0.0), box(x=4.0, z=12.0)) == 0.0  # share a corner
    r = math.pi / 4
    side = 2 * math.sqrt(2)  # squares rotated 45 degrees, touching along a diagonal edge
    a = box(l=side, w=side, x=0.0, z=0.0, ry=r)
    b = box(l=side, w=side, x=2 * math.cos(r) * 2 * math.cos(r), z=-2 * math.sin(r) * 2 * math.cos(r), ry=r)
    assert bev(a, b) == pytest.approx(0.0, abs=1e-12)
    assert bev(box(x=0.0), box(x=10.0)) == 0.0


def test_degenerate_boxes_overlap_nothing():
    dc = [-1.0, -1.0, -1.0, -1000.0, -1000.0, -1000.0, -10.0]  # a KITTI DontCare "box"
    assert bev(box(), dc) == 0.0
    assert bev(box(), box(l=0.0)) == 0.0
    assert iou.box3d_overlap(np.array([box()]), np.array([dc]), "a")[0, 0] == 0.0


def test_3d_overlap_uses_the_vertical_extent_above_the_bottom():
    a = np.array([box(h=2.0, y=1.0)])  # spans y in [-1, 1]
    b = np.array([box(h=2.0, y=2.0)])  # spans y in [0, 2]: half the height shared
    assert iou.box3d_overlap(a, b)[0, 0] == pytest.approx(1 / 3, abs=1e-12)
    c = np.array([box(h=2.0, y=3.0)])  # spans [1, 3]: touches a at y = 1
    assert iou.box3d_overlap(a, c)[0, 0] == 0.0
    assert iou.bev_overlap(a, c)[0, 0] == pytest.approx(1.0, abs=1e-12)
    small = np.array([box(h=1.0, y=1.0)])  # [0, 1] inside a's [-1, 1]
    assert iou.box3d_overlap(small, a, "a")[0, 0] == pytest.approx(1.0, abs=1e-12)
    assert iou.box3d_overlap(small, a)[0, 0] == pytest.approx(0.5, abs=1e-12)


def test_box2d_overlap_as_the_devkit():
    a = np.array([[0.0, 0.0, 10.0, 10.0]])
    b = np.array([[5.0, 0.0, 15.0, 10.0], [10.0, 0.0, 20.0, 10.0], [2.0, 2.0, 4.0, 4.0]])
    np.testing.assert_allclose(iou.box2d_overlap(a, b), [[50 / 150, 0.0, 4 / 100]])
    np.testing.assert_allclose(iou.box2d_overlap(b, a, "a"), [[0.5], [0.0], [1.0]])


# ---- against the reference and independent algorithms ----


def random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    b = np.column_stack([
        rng.uniform(1, 2, n), rng.uniform(0.3, 3, n), rng.uniform(0.3, 6, n), rng.uniform(-2, 2, n),
        rng.uniform(1, 2, n), rng.uniform(8, 12, n), rng.uniform(-math.pi, math.pi, n),
    ])  # fmt: skip
    b[: n // 4, 6] = np.round(b[: n // 4, 6] / (math.pi / 2)) * (math.pi / 2)  # axis-aligned pairs too
    return b


def test_fast_matches_reference_and_independent_clipper():
    rng = np.random.default_rng(1)
    a, b = random_boxes(rng, 40), random_boxes(rng, 30)
    ia, ib = np.repeat(np.arange(40), 30), np.tile(np.arange(30), 40)
    fast = iou.bev_intersection_pairs(a, b, ia, ib).reshape(40, 30)
    ref = iou.bev_intersection_reference(a, b)
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    assert np.count_nonzero(fast > 0) > 100  # the random set really overlaps
    ca, cb = bev_corners(a), bev_corners(b)
    hull = np.array([[hull_intersection_area(ca[j], cb[i]) for i in range(30)] for j in range(40)])
    np.testing.assert_allclose(fast, hull, rtol=1e-9, atol=1e-9)


def test_intersection_against_sampling():
    rng = np.random.default_rng(2)
    a, b = random_boxes(rng, 5), random_boxes(rng, 5)
    ca, cb = bev_corners(a), bev_corners(b)
    inter = iou.bev_intersection_reference(a, b)
    for j in range(5):
        for i in range(5):
            cell = 16 / 250**2
            assert inter[j, i] == pytest.approx(sampled_intersection_area(ca[j], cb[i]), abs=0.02 + 50 * cell)


def test_pairs_stay_within_frames():
    ia, ib, off = iou.pairs_within_frames(np.array([0, 2, 2, 5]), np.array([0, 1, 3, 4]))
    # frame 0: a 0..1 x b 0; frame 1: no a; frame 2: a 2..4 x b 3
    assert ia.tolist() == [0, 1, 2, 3, 4]
    assert ib.tolist() == [0, 0, 3, 3, 3]
    assert off.tolist() == [0, 2, 2, 5]
    ia, ib, off = iou.pairs_within_frames(np.array([0, 2]), np.array([0, 3]))
    assert list(zip(ia.tolist(), ib.tolist())) == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        iou.bev_overlap(np.zeros((2, 6)), np.zeros((1, 7)))
    with pytest.raises(ValueError):
        iou.box2d_overlap(np.zeros((1, 4)), np.zeros((1, 4)), "b")  # type: ignore[arg-type]
