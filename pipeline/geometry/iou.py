"""Overlap of boxes: axis-aligned image boxes, rotated bird's-eye-view rectangles and 3D camera boxes.

Shape glossary: N boxes ``a``, M boxes ``b``, P index pairs ``(ia, ib)``.

* Image boxes: (N, 4) float ``(left, top, right, bottom)`` in pixels (KITTI ``bbox``).
* Camera boxes: (N, 7) float ``(h, w, l, x, y, z, ry)`` in the rect camera frame, metres / radians
  (:mod:`pipeline.geometry.boxes`). The BEV footprint is the rotated ``l x w`` rectangle in the
  ``(x, z)`` plane; the vertical extent is ``[y - h, y]`` (y points down, ``y`` is the bottom).

Every overlap takes a ``criterion``, as the KITTI object devkit does: ``"union"`` gives the
intersection over union; ``"a"`` gives the intersection over the size (area or volume) of box ``a``
(the devkit's criterion 0, used for the fraction of a detection inside a DontCare region). A box of
non-positive size has no intersection with anything, and a zero denominator gives 0.

The BEV intersection of two rectangles is the area of their convex intersection, found by clipping
one quad by the four edge half-planes of the other (Sutherland-Hodgman) in float64. Identical,
nested, touching (area 0) and disjoint boxes are all exact up to rounding. :func:`bev_intersection_reference`
is the plain version; the numba kernels behind :func:`bev_intersection_pairs` are tested against it.
Overlaps are computed only for the pairs asked for: :func:`pairs_within_frames` lists the pairs of
one frame after another, so nothing is ever compared across frames.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numba import njit

from pipeline.geometry.boxes import bev_corners

Criterion = Literal["union", "a"]

# Sutherland-Hodgman adds at most one vertex per clip edge for convex input (4 + 4 = 8); rounding on
# nearly collinear edges can add a few more, so the work buffers are generously sized.
_CLIP_BUFFER = 64


def _check_criterion(criterion: str) -> None:
    if criterion not in ("union", "a"):
        raise ValueError(f"criterion must be 'union' or 'a', got {criterion!r}")


def _as_boxes(boxes: np.ndarray, width: int, name: str) -> np.ndarray:
    b = np.ascontiguousarray(boxes, dtype=np.float64)
    if b.size == 0:
        b = b.reshape(0, width)
    if b.ndim != 2 or b.shape[1] != width:
        raise ValueError(f"{name} must have shape (N, {width}), got {b.shape}")
    return b


def _ratio(inter: np.ndarray, denom: np.ndarray) -> np.ndarray:
    """``inter / denom`` with 0 where the denominator is not positive."""
    out = np.zeros_like(inter)
    ok = denom > 0
    out[ok] = inter[ok] / denom[ok]
    return out


def pairs_within_frames(
    offsets_a: np.ndarray, offsets_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs ``(a, b)`` of the same frame, frame after frame.

    ``offsets_a`` (F + 1,) and ``offsets_b`` (F + 1,): boxes of frame f are rows
    ``offsets[f]:offsets[f + 1]`` of their (flat) arrays. Returns ``ia`` (P,), ``ib`` (P,) global row
    indices and ``pair_offsets`` (F + 1,): the pairs of frame f are ``pair_offsets[f]:pair_offsets[f + 1]``,
    row-major over (a, b), i.e. pair ``pair_offsets[f] + j * n_b + i`` is (a_j, b_i) of that frame.
    """
    oa = np.asarray(offsets_a, np.int64)
    ob = np.asarray(offsets_b, np.int64)
    if oa.shape != ob.shape or oa.ndim != 1 or len(oa) == 0:
        raise ValueError(f"offsets must both have shape (F + 1,), got {oa.shape} and {ob.shape}")
    na, nb = np.diff(oa), np.diff(ob)
    counts = na * nb
    pair_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    frame = np.repeat(np.arange(len(counts)), counts)
    local = np.arange(pair_offsets[-1], dtype=np.int64) - pair_offsets[frame]
    nb_f = nb[frame]
    ia = oa[frame] + local // np.maximum(nb_f, 1)
    ib = ob[frame] + local % np.maximum(nb_f, 1)
    return ia, ib, pair_offsets


# ---------------------------------------------------------------------------------------------------
# Image boxes
# ---------------------------------------------------------------------------------------------------


def box2d_overlap_pairs(
    a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray, criterion: Criterion = "union"
) -> np.ndarray:
    """(N, 4), (M, 4) image boxes (pixels) and (P,) index pairs -> (P,) overlap of ``a[ia]`` with ``b[ib]``.

    As the devkit's ``imageBoxOverlap``: no +1 pixel convention; width or height <= 0 gives 0.
    """
    _check_criterion(criterion)
    a = _as_boxes(a, 4, "a")[ia]
    b = _as_boxes(b, 4, "b")[ib]
    w = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    h = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    inter = np.where((w > 0) & (h > 0), w * h, 0.0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    if criterion == "a":
        return _ratio(inter, area_a)
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return _ratio(inter, area_a + area_b - inter)


def box2d_overlap(a: np.ndarray, b: np.ndarray, criterion: Criterion = "union") -> np.ndarray:
    """(N, 4), (M, 4) image boxes (pixels) -> (N, M) overlap (see :func:`box2d_overlap_pairs`)."""
    ia, ib = _all_pairs(len(_as_boxes(a, 4, "a")), len(_as_boxes(b, 4, "b")))
    return box2d_overlap_pairs(a, b, ia, ib, criterion).reshape(len(a), len(b))


def _all_pairs(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    return np.repeat(np.arange(n), m), np.tile(np.arange(m), n)


# ---------------------------------------------------------------------------------------------------
# Rotated BEV rectangles: plain reference
# ---------------------------------------------------------------------------------------------------


def _signed_area(poly: list[tuple[float, float]]) -> float:
    s = 0.0
    for k in range(len(poly)):
        x0, y0 = poly[k]
        x1, y1 = poly[(k + 1) % len(poly)]
        s += x0 * y1 - x1 * y0
    return s / 2


def convex_intersection_area_reference(p: np.ndarray, q: np.ndarray) -> float:
    """Area of the intersection of two convex polygons (K, 2) and (L, 2), any winding (plain Python).

    Sutherland-Hodgman: the subject ``p`` is clipped in turn by the inner half-plane of each edge of
    ``q``; a point on an edge counts as inside, so touching polygons give a degenerate result of area 0.
    """
    subject = [(float(x), float(y)) for x, y in np.asarray(p, np.float64)]
    clip = [(float(x), float(y)) for x, y in np.asarray(q, np.float64)]
    if _signed_area(subject) < 0:
        subject.reverse()
    if _signed_area(clip) < 0:
        clip.reverse()
    for k in range(len(clip)):
        (ex0, ey0), (ex1, ey1) = clip[k], clip[(k + 1) % len(clip)]
        side = [(ex1 - ex0) * (y - ey0) - (ey1 - ey0) * (x - ex0) for x, y in subject]  # >= 0 inside
        out: list[tuple[float, float]] = []
        for i in range(len(subject)):
            j = (i + 1) % len(subject)
            if side[i] >= 0:
                out.append(subject[i])
            if (side[i] >= 0) != (side[j] >= 0):
                t = side[i] / (side[i] - side[j])
                (x0, y0), (x1, y1) = subject[i], subject[j]
                out.append((x0 + t * (x1 - x0), y0 + t * (y1 - y0)))
        subject = out
        if not subject:
            return 0.0
    return max(_signed_area(subject), 0.0)


def bev_intersection_reference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 7), (M, 7) camera boxes -> (N, M) BEV intersection areas in m^2 (plain reference)."""
    a = _as_boxes(a, 7, "a")
    b = _as_boxes(b, 7, "b")
    out = np.zeros((len(a), len(b)))
    valid_a = np.all(a[:, 1:3] > 0, axis=1)
    valid_b = np.all(b[:, 1:3] > 0, axis=1)
    ca = bev_corners(np.where(valid_a[:, None], a, 1.0))
    cb = bev_corners(np.where(valid_b[:, None], b, 1.0))
    for j in range(len(a)):
        for i in range(len(b)):
            if valid_a[j] and valid_b[i]:
                out[j, i] = convex_intersection_area_reference(ca[j], cb[i])
    return out


# ---------------------------------------------------------------------------------------------------
# Rotated BEV rectangles: numba kernels
# ---------------------------------------------------------------------------------------------------


@njit(cache=True)
def _quad(box: np.ndarray, out: np.ndarray) -> None:
    """BEV corners (x, z) of one camera box into ``out`` (4, 2), counter-clockwise in (x, z)."""
    l2, w2 = box[2] / 2.0, box[1] / 2.0
    c, s = np.cos(box[6]), np.sin(box[6])
    # (a, b) = (+,+), (-,+), (-,-), (+,-): the reverse of the module-diagram order of boxes.bev_corners,
    # which is clockwise in (x, z); the clipper needs a counter-clockwise clip polygon.
    sa = (1.0, -1.0, -1.0, 1.0)
    sb = (1.0, 1.0, -1.0, -1.0)
    for k in range(4):
        a, b = sa[k] * l2, sb[k] * w2
        out[k, 0] = box[3] + a * c + b * s
        out[k, 1] = box[5] - a * s + b * c


@njit(cache=True)
def _clip_area(p: np.ndarray, q: np.ndarray, buf_a: np.ndarray, buf_b: np.ndarray) -> float:
    """Area of the intersection of two counter-clockwise quads (4, 2); buffers (_CLIP_BUFFER, 2)."""
    n = 4
    for k in range(4):
        buf_a[k, 0] = p[k, 0]
        buf_a[k, 1] = p[k, 1]
    src, dst = buf_a, buf_b
    for e in range(4):
        ex0, ey0 = q[e, 0], q[e, 1]
        dx, dy = q[(e + 1) % 4, 0] - ex0, q[(e + 1) % 4, 1] - ey0
        m = 0
        for k in range(n):
            k1 = (k + 1) % n
            cx, cy = src[k, 0], src[k, 1]
            nx, ny = src[k1, 0], src[k1, 1]
            sc = dx * (cy - ey0) - dy * (cx - ex0)
            sn = dx * (ny - ey0) - dy * (nx - ex0)
            if m + 2 > dst.shape[0]:
                break
            if sc >= 0.0:
                dst[m, 0], dst[m, 1] = cx, cy
                m += 1
            if (sc >= 0.0) != (sn >= 0.0):
                t = sc / (sc - sn)
                dst[m, 0], dst[m, 1] = cx + t * (nx - cx), cy + t * (ny - cy)
                m += 1
        if m == 0:
            return 0.0
        src, dst = dst, src
        n = m
    area = 0.0
    for k in range(n):
        k1 = (k + 1) % n
        area += src[k, 0] * src[k1, 1] - src[k1, 0] * src[k, 1]
    return max(area / 2.0, 0.0)


@njit(cache=True)
def _bev_intersection_pairs(a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    out = np.zeros(len(ia))
    pa = np.empty((4, 2))
    pb = np.empty((4, 2))
    buf_a = np.empty((_CLIP_BUFFER, 2))
    buf_b = np.empty((_CLIP_BUFFER, 2))
    for k in range(len(ia)):
        ba, bb = a[ia[k]], b[ib[k]]
        if ba[1] <= 0.0 or ba[2] <= 0.0 or bb[1] <= 0.0 or bb[2] <= 0.0:
            continue
        # A cheap reject on the circumscribed circles saves the clipping for far-apart pairs.
        dx, dz = ba[3] - bb[3], ba[5] - bb[5]
        ra = 0.5 * np.sqrt(ba[1] * ba[1] + ba[2] * ba[2])
        rb = 0.5 * np.sqrt(bb[1] * bb[1] + bb[2] * bb[2])
        if dx * dx + dz * dz >= (ra + rb) * (ra + rb):
            continue
        _quad(ba, pa)
        _quad(bb, pb)
        out[k] = _clip_area(pa, pb, buf_a, buf_b)
    return out


def bev_intersection_pairs(a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """(N, 7), (M, 7) camera boxes and (P,) index pairs -> (P,) BEV intersection areas (m^2), float64."""
    a = _as_boxes(a, 7, "a")
    b = _as_boxes(b, 7, "b")
    ia = np.ascontiguousarray(ia, np.int64)
    ib = np.ascontiguousarray(ib, np.int64)
    if ia.shape != ib.shape or ia.ndim != 1:
        raise ValueError(f"index pairs must be two (P,) arrays, got {ia.shape} and {ib.shape}")
    return _bev_intersection_pairs(a, b, ia, ib)


def bev_overlap_pairs(
    a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray, criterion: Criterion = "union",
    inter: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """(P,) BEV overlap of camera boxes ``a[ia]`` and ``b[ib]`` (``inter``: precomputed intersections)."""
    _check_criterion(criterion)
    a = _as_boxes(a, 7, "a")
    b = _as_boxes(b, 7, "b")
    if inter is None:
        inter = bev_intersection_pairs(a, b, ia, ib)
    area_a = a[ia, 1] * a[ia, 2]
    if criterion == "a":
        return _ratio(inter, area_a)
    return _ratio(inter, area_a + b[ib, 1] * b[ib, 2] - inter)


def box3d_overlap_pairs(
    a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray, criterion: Criterion = "union",
    inter: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """(P,) 3D overlap of camera boxes ``a[ia]`` and ``b[ib]``: BEV intersection times the overlap of
    the vertical extents ``[y - h, y]`` (``inter``: precomputed BEV intersections)."""
    _check_criterion(criterion)
    a = _as_boxes(a, 7, "a")
    b = _as_boxes(b, 7, "b")
    if inter is None:
        inter = bev_intersection_pairs(a, b, ia, ib)
    ya, yb = a[ia, 4], b[ib, 4]
    dy = np.minimum(ya, yb) - np.maximum(ya - a[ia, 0], yb - b[ib, 0])
    inter_vol = inter * np.maximum(dy, 0.0)
    vol_a = a[ia, 0] * a[ia, 1] * a[ia, 2]
    if criterion == "a":
        return _ratio(inter_vol, vol_a)
    return _ratio(inter_vol, vol_a + b[ib, 0] * b[ib, 1] * b[ib, 2] - inter_vol)


def bev_overlap(a: np.ndarray, b: np.ndarray, criterion: Criterion = "union") -> np.ndarray:
    """(N, 7), (M, 7) camera boxes -> (N, M) BEV overlap (IoU for ``"union"``)."""
    n, m = len(_as_boxes(a, 7, "a")), len(_as_boxes(b, 7, "b"))
    ia, ib = _all_pairs(n, m)
    return bev_overlap_pairs(a, b, ia, ib, criterion).reshape(n, m)


def box3d_overlap(a: np.ndarray, b: np.ndarray, criterion: Criterion = "union") -> np.ndarray:
    """(N, 7), (M, 7) camera boxes -> (N, M) 3D overlap (IoU for ``"union"``)."""
    n, m = len(_as_boxes(a, 7, "a")), len(_as_boxes(b, 7, "b"))
    ia, ib = _all_pairs(n, m)
    return box3d_overlap_pairs(a, b, ia, ib, criterion).reshape(n, m)
