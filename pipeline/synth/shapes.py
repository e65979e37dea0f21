"""Labelled object models built from primitive parts: Car, Van, Truck, Pedestrian, Cyclist.

Parts are given in the *object frame* ``(a, u, b)``: ``a`` along the heading (the KITTI box length
axis), ``u`` up, ``b`` across (the width axis), metres, origin at the bottom centre of the object's
3D box. :func:`normalise` computes the exact extent of the parts (the tight label box) and shifts
them so the box is centred and rests at ``u = 0``. The scene maps ``(a, u, b)`` to the rect frame
with ``x = a cos(ry) + b sin(ry)``, ``y = y_ground - u``, ``z = -a sin(ry) + b cos(ry)``
(the convention of :mod:`pipeline.geometry.boxes`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.synth.primitives import KIND_BOX, KIND_CYLINDER, KIND_ELLIPSOID, N_MAT
from pipeline.synth.textures import PAT_NOISE

SEM_PERSON, SEM_RIDER, SEM_CAR, SEM_TRUCK, SEM_BICYCLE = 11, 12, 13, 14, 18
_EYE = np.eye(3)
# Linear reflectances of common car paints.
_PAINTS = np.array([
    [0.75, 0.75, 0.74], [0.50, 0.52, 0.55], [0.28, 0.29, 0.31], [0.05, 0.05, 0.06], [0.55, 0.06, 0.05],
    [0.08, 0.15, 0.45], [0.04, 0.06, 0.18], [0.10, 0.30, 0.15], [0.70, 0.55, 0.10], [0.30, 0.18, 0.10],
])  # fmt: skip
_CLOTHES = np.array([
    [0.05, 0.05, 0.06], [0.12, 0.14, 0.30], [0.35, 0.33, 0.30], [0.55, 0.10, 0.08], [0.10, 0.30, 0.15],
    [0.60, 0.60, 0.58], [0.40, 0.30, 0.18], [0.20, 0.20, 0.22], [0.65, 0.50, 0.15],
])  # fmt: skip


@dataclass(frozen=True)
class Part:
    """One primitive of an object model: ``rot`` (3, 3) local -> object frame, ``centre`` (3,) and
    ``half`` (3,) metres in the object frame, Cityscapes class ``sem``, material row ``mat``."""

    kind: int
    rot: np.ndarray
    centre: np.ndarray
    half: np.ndarray
    sem: int
    mat: np.ndarray


def material(
    rng: np.random.Generator, c1: np.ndarray, c2: np.ndarray, freq: float, contrast: float, reflect: float,
    pattern: int = PAT_NOISE, param: float = 0.0,
) -> np.ndarray:
    """A material row (see :mod:`.textures`) with a fresh texture seed."""
    m = np.zeros(N_MAT)
    m[0:3], m[3:6] = np.clip(c1, 0, 1), np.clip(c2, 0, 1)
    m[6:10] = pattern, freq, contrast, reflect
    m[10], m[11] = rng.integers(0, 2**31 - 1), param
    return m


def axis_frame(axis: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """(3, 3) orthonormal frame whose third column is ``axis`` and first lies towards ``hint``."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.asarray(hint, float) - np.dot(hint, z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float], sem: int, mat: np.ndarray) -> Part:
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return Part(KIND_BOX, _EYE, (lo_a + hi_a) / 2, (hi_a - lo_a) / 2, sem, mat)


def _rod(p0: np.ndarray, p1: np.ndarray, radius: float, sem: int, mat: np.ndarray) -> Part:
    """Cylinder of ``radius`` from object-frame point ``p0`` to ``p1``."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    hint = np.array([0.0, 0, 1]) if abs(axis[2]) < 0.9 * np.linalg.norm(axis) else np.array([1.0, 0, 0])
    half = np.array([radius, radius, np.linalg.norm(axis) / 2])
    return Part(KIND_CYLINDER, axis_frame(axis, hint), (p0 + p1) / 2, half, sem, mat)


def _wheel(a: float, b: float, radius: float, half_width: float, sem: int, mat: np.ndarray) -> Part:
    return Part(KIND_CYLINDER, _EYE, np.array([a, radius, b]), np.array([radius, radius, half_width]), sem, mat)


def _blob(centre: tuple[float, float, float], half: tuple[float, float, float], sem: int, mat: np.ndarray,
          rot: np.ndarray = _EYE) -> Part:  # fmt: skip
    return Part(KIND_ELLIPSOID, rot, np.asarray(centre, float), np.asarray(half, float), sem, mat)


def part_extent(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Exact object-frame axis-aligned extent ``(lo, hi)`` (3,) of one part, metres."""
    r, h = part.rot, part.half
    if part.kind == KIND_BOX:
        e = np.abs(r) @ h
    elif part.kind == KIND_ELLIPSOID:
        e = np.sqrt((r**2) @ (h**2))
    else:  # the end discs dominate: |axis_i| hz + the disc's half extent
        e = np.abs(r[:, 2]) * h[2] + np.sqrt((r[:, 0] * h[0]) ** 2 + (r[:, 1] * h[1]) ** 2)
    return part.centre - e, part.centre + e


def normalise(parts: list[Part]) -> tuple[list[Part], np.ndarray]:
    """Shift ``parts`` so their tight box has its bottom centre at the origin; returns the parts and
    the box dimensions ``(h, w, l)`` (metres)."""
    ext = [part_extent(p) for p in parts]
    lo = np.min([e[0] for e in ext], axis=0)
    hi = np.max([e[1] for e in ext], axis=0)
    shift = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    moved = [replace(p, centre=p.centre - shift) for p in parts]
    size = hi - lo
    return moved, np.array([size[1], size[2], size[0]])


def car(rng: np.random.Generator) -> list[Part]:
    """A car: body, glass cabin, roof, four wheels (KITTI Car mean h 1.53, w 1.63, l 3.88 m)."""
    L = float(np.clip(rng.normal(3.9, 0.35), 3.2, 4.9))
    W = float(np.clip(rng.normal(1.66, 0.08), 1.45, 1.9))
    H = float(np.clip(rng.normal(1.52, 0.09), 1.35, 1.8))
    return _vehicle_body(rng, L, W, H, SEM_CAR, cabin=(-0.36, 0.14), body_top=0.58)


def van(rng: np.random.Generator) -> list[Part]:
    """A van: tall body with a short bonnet (KITTI Van mean h 2.2, w 1.9, l 5.1 m)."""
    L = float(np.clip(rng.normal(5.0, 0.4), 4.3, 5.9))
    W = float(np.clip(rng.normal(1.9, 0.08), 1.7, 2.1))
    H = float(np.clip(rng.normal(2.15, 0.15), 1.85, 2.5))
    return _vehicle_body(rng, L, W, H, SEM_CAR, cabin=(-0.5, 0.3), body_top=0.5)


def _vehicle_body(rng: np.random.Generator, L: float, W: float, H: float, sem: int,
                  cabin: tuple[float, float], body_top: float) -> list[Part]:  # fmt: skip
    paint = _PAINTS[rng.integers(len(_PAINTS))] * rng.uniform(0.85, 1.1)
    body = material(rng, paint * 0.8, paint * 1.15, 2.0, 1.5, rng.uniform(0.2, 0.4))
    glass = material(rng, np.array([0.015, 0.018, 0.022]), np.array([0.09, 0.1, 0.12]), 1.5, 2.0, 0.05)
    rubber = material(rng, np.array([0.03, 0.03, 0.03]), np.array([0.12, 0.12, 0.12]), 6.0, 1.5, 0.08)
    r = float(np.clip(0.19 * H + rng.normal(0, 0.015), 0.27, 0.42))
    top = H * body_top
    a0, a1 = cabin[0] * L, cabin[1] * L
    parts = [
        _box((-L / 2, 0.22 + 0.2 * r, -W / 2), (L / 2, top, W / 2), sem, body),
        _box((a0, top - 0.01, -W / 2 * 0.86), (a1, H - 0.05, W / 2 * 0.86), sem, glass),
        _box((a0 + 0.1, H - 0.06, -W / 2 * 0.82), (a1 - 0.05, H, W / 2 * 0.82), sem, body),
    ]
    axle = 0.38 * L
    for a in (axle, -axle):
        for b in (W / 2 - 0.12, -(W / 2 - 0.12)):
            parts.append(_wheel(a, b, r, 0.105, sem, rubber))
    return parts


def truck(rng: np.random.Generator) -> list[Part]:
    """A box truck: cab, cargo box, chassis and six wheels (KITTI Truck mean h 3.3, w 2.6, l 10 m)."""
    L, W, H = rng.uniform(6.5, 11.0), rng.uniform(2.3, 2.6), rng.uniform(2.9, 3.6)
    paint = _PAINTS[rng.integers(len(_PAINTS))]
    cab = material(rng, paint * 0.8, paint * 1.15, 2.0, 1.5, 0.3)
    cargo = material(rng, np.full(3, rng.uniform(0.4, 0.75)), np.full(3, 0.3), 1.0, 1.2, 0.35)
    dark = material(rng, np.full(3, 0.04), np.full(3, 0.15), 4.0, 1.5, 0.08)
    r = 0.5
    parts = [
        _box((L / 2 - 2.3, 0.5, -W / 2), (L / 2, H * 0.82, W / 2), SEM_TRUCK, cab),
        _box((-L / 2, 0.95, -W / 2), (L / 2 - 2.45, H, W / 2), SEM_TRUCK, cargo),
        _box((-L / 2 + 0.4, 0.5, -W / 2 * 0.8), (L / 2 - 0.3, 0.95, W / 2 * 0.8), SEM_TRUCK, dark),
    ]
    for a in (L / 2 - 1.3, -L / 2 + 1.9, -L / 2 + 0.8):
        for b in (W / 2 - 0.16, -(W / 2 - 0.16)):
            parts.append(_wheel(a, b, r, 0.15, SEM_TRUCK, dark))
    return parts


def _person(rng: np.random.Generator, H: float, sem: int) -> tuple[list[Part], dict[str, np.ndarray]]:
    """Head, torso, arms of a person of height ``H`` (legs are added by the caller); returns the parts
    and the joints (hip, shoulder) in the object frame."""
    shirt = material(rng, _CLOTHES[rng.integers(len(_CLOTHES))], _CLOTHES[rng.integers(len(_CLOTHES))] * 0.6,
                     6.0, 1.2, rng.uniform(0.2, 0.4))  # fmt: skip
    skin_c = np.array([0.55, 0.38, 0.28]) * rng.uniform(0.35, 1.1)
    skin = material(rng, skin_c, skin_c * 0.7, 10.0, 1.0, 0.3)
    hip, shoulder = 0.52 * H, 0.81 * H
    parts = [
        _blob((0, (hip + shoulder) / 2 + 0.02 * H, 0), (0.13, (shoulder - hip) / 2 + 0.04 * H, 0.2), sem, shirt),
        _blob((0.01, H - 0.115, 0), (0.1, 0.115, 0.085), sem, skin),
    ]
    return parts, {"hip": np.array([0, hip, 0]), "shoulder": np.array([0, shoulder, 0]), "shirt": shirt,
                   "skin": skin}  # fmt: skip


def pedestrian(rng: np.random.Generator) -> list[Part]:
    """A walking pedestrian: legs, torso, head, arms (KITTI mean h 1.76, w 0.66, l 0.84 m)."""
    H = float(np.clip(rng.normal(1.75, 0.09), 1.45, 1.98))
    parts, j = _person(rng, H, SEM_PERSON)
    trousers = material(rng, _CLOTHES[rng.integers(len(_CLOTHES))], np.full(3, 0.03), 5.0, 1.2, 0.25)
    swing = np.deg2rad(rng.uniform(-28, 28))
    hip, shoulder = j["hip"], j["shoulder"]
    leg = hip[1]
    for side, s in ((0.09, 1.0), (-0.09, -1.0)):
        foot = np.array([np.sin(s * swing) * leg, 0.0, side])
        parts.append(_rod(hip + np.array([0, 0, side]), foot, 0.075, SEM_PERSON, trousers))
        hand = shoulder + np.array([-np.sin(s * swing) * 0.36 * H, -0.34 * H, side * 2.7])
        parts.append(_rod(shoulder + np.array([0, -0.02, side * 2.5]), hand, 0.045, SEM_PERSON, j["shirt"]))
    return parts


def cyclist(rng: np.random.Generator) -> list[Part]:
    """A rider on a bicycle; rider parts are class rider, bicycle parts bicycle; one label box covers both
    (KITTI Cyclist mean h 1.74, w 0.6, l 1.76 m)."""
    R = rng.uniform(0.32, 0.36)
    frame_c = _CLOTHES[rng.integers(len(_CLOTHES))]
    frame = material(rng, frame_c, frame_c * 0.5, 5.0, 1.0, 0.3)
    tyre = material(rng, np.full(3, 0.03), np.full(3, 0.1), 8.0, 1.5, 0.1)
    wb = rng.uniform(0.5, 0.56)
    bb, head, seat = np.array([0, 0.3, 0]), np.array([wb - 0.1, 0.92, 0]), np.array([-0.14, 0.92, 0])
    bike = [
        _wheel(wb, 0.0, R, 0.025, SEM_BICYCLE, tyre), _wheel(-wb, 0.0, R, 0.025, SEM_BICYCLE, tyre),
        _rod(bb, head, 0.025, SEM_BICYCLE, frame), _rod(bb, seat, 0.025, SEM_BICYCLE, frame),
        _rod(seat, head, 0.022, SEM_BICYCLE, frame), _rod(np.array([wb, R, 0]), head, 0.02, SEM_BICYCLE, frame),
        _rod(np.array([-wb, R, 0]), seat, 0.02, SEM_BICYCLE, frame),
        _rod(head + np.array([0.03, 0.08, -0.28]), head + np.array([0.03, 0.08, 0.28]), 0.018, SEM_BICYCLE, frame),
    ]  # fmt: skip
    H = float(np.clip(rng.normal(1.75, 0.08), 1.55, 1.95))
    rider, j = _person(rng, H, SEM_RIDER)
    lean = np.deg2rad(rng.uniform(25, 45))
    lift = seat + np.array([0.0, 0.05, 0])
    rot = np.array([[np.cos(lean), np.sin(lean), 0], [-np.sin(lean), np.cos(lean), 0], [0, 0, 1.0]])
    placed = []
    for p in rider:  # lean the upper body forward about the saddle
        c = lift + rot @ (p.centre - j["hip"])
        placed.append(replace(p, rot=rot @ p.rot, centre=c))
    shoulder = lift + rot @ (j["shoulder"] - j["hip"])
    trousers = material(rng, _CLOTHES[rng.integers(len(_CLOTHES))], np.full(3, 0.03), 5.0, 1.2, 0.25)
    crank = rng.uniform(0, 2 * np.pi)
    for side, phase in ((0.1, 0.0), (-0.1, np.pi)):
        pedal = bb + np.array([0.17 * np.cos(crank + phase), 0.17 * np.sin(crank + phase), side])
        knee = (lift + pedal) / 2 + np.array([0.2, 0.08, 0])
        placed.append(_rod(lift + np.array([0, 0, side]), knee, 0.07, SEM_RIDER, trousers))
        placed.append(_rod(knee, pedal, 0.06, SEM_RIDER, trousers))
        grip = head + np.array([0.03, 0.08, side * 2.4])
        placed.append(_rod(shoulder + np.array([0, 0, side * 2.1]), grip, 0.04, SEM_RIDER, j["shirt"]))
    return bike + placed
