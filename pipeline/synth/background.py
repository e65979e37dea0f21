"""Background clutter of a street scene: buildings, walls, poles, trees, bushes, far buildings.

All of it is unlabelled (instance id 0) and carries its Cityscapes class (building 2, wall 3, pole 5,
vegetation 8). Buildings and walls stand beyond the sidewalks, where no labelled object is placed;
poles, trees and bushes are placed only where their footprint is free of the labelled objects'
footprints, so nothing interpenetrates a labelled object. Everything reaches 1 m below the ground, so
a tilted ground plane never leaves a gap under it (the plane hides the buried part).
"""

from __future__ import annotations

import numpy as np

from pipeline.synth.primitives import KIND_BOX, KIND_CYLINDER, KIND_ELLIPSOID, PrimitiveBuilder
from pipeline.synth.scene import Street, footprint, is_free, object_frame
from pipeline.synth.shapes import axis_frame, material
from pipeline.synth.textures import PAT_BRICKS, PAT_CHECKER, PAT_NOISE, PAT_WINDOWS

SEM_BUILDING, SEM_WALL, SEM_POLE, SEM_VEGETATION = 2, 3, 5, 8
BURY = 1.0  # metres every background solid extends below the ground
_FACADES = np.array([[0.62, 0.56, 0.45], [0.70, 0.68, 0.62], [0.42, 0.20, 0.13], [0.45, 0.45, 0.47],
                     [0.55, 0.45, 0.35], [0.75, 0.72, 0.55], [0.30, 0.30, 0.33]])  # fmt: skip


def _upright_box(builder: PrimitiveBuilder, street: Street, s: float, f: float, length: float, depth: float,
                 height: float, sem: int, mat: np.ndarray) -> None:  # fmt: skip
    """Street-aligned box: ``length`` along the street, ``depth`` across, standing on ground point (s, f)."""
    ry = street.heading_ry(0.0)
    m = object_frame(ry)
    centre = street.point(s, f) + m[:, 1] * (height - BURY) / 2
    builder.add(KIND_BOX, m, centre, np.array([length / 2, (height + BURY) / 2, depth / 2]), 0, sem, mat)


def _facade(rng: np.random.Generator) -> np.ndarray:
    c = _FACADES[rng.integers(len(_FACADES))] * rng.uniform(0.8, 1.15)
    if rng.random() < 0.7:
        glass = np.array([0.05, 0.07, 0.1]) * rng.uniform(0.6, 2.0)
        return material(rng, c, glass, 1 / rng.uniform(2.8, 3.6), 1.2, rng.uniform(0.25, 0.4),
                        PAT_WINDOWS, rng.uniform(2.2, 4.0))  # fmt: skip
    return material(rng, c, c * 0.45, 1 / rng.uniform(0.07, 0.09), 1.2, 0.3, PAT_BRICKS)


def add_buildings(rng: np.random.Generator, builder: PrimitiveBuilder, street: Street) -> None:
    """Rows of buildings beyond both sidewalks (with gaps, walls and hedges), and a far row across."""
    for side in (-1, 1):
        edge = street.walks[0] if side < 0 else street.walks[1]
        f = -60.0 + rng.uniform(0, 10)
        while f < 170:
            length = rng.uniform(8, 30)
            if rng.random() < 0.75:
                setback = rng.uniform(0, 6) if rng.random() < 0.5 else 0.0
                depth = rng.uniform(8, 16)
                s = edge + side * (setback + depth / 2)
                _upright_box(builder, street, s, f + length / 2, length, depth, rng.uniform(4, 22),
                             SEM_BUILDING, _facade(rng))  # fmt: skip
                if setback > 1.5 and rng.random() < 0.5:
                    _hedge_or_wall(rng, builder, street, edge + side * 0.4, f + length / 2, length)
            else:
                _hedge_or_wall(rng, builder, street, edge + side * 0.4, f + length / 2, length)
            f += length + (rng.uniform(2, 12) if rng.random() < 0.35 else 0.0)
    for _ in range(rng.integers(3, 8)):  # far skyline closing the street
        width = rng.uniform(15, 50)
        _upright_box(builder, street, rng.uniform(-70, 70), rng.uniform(140, 230), width, rng.uniform(10, 20),
                     rng.uniform(8, 40), SEM_BUILDING, _facade(rng))  # fmt: skip


def _hedge_or_wall(rng: np.random.Generator, builder: PrimitiveBuilder, street: Street, s: float, f: float,
                   length: float) -> None:  # fmt: skip
    if rng.random() < 0.5:
        c = np.array([0.45, 0.43, 0.4]) * rng.uniform(0.6, 1.3)
        pattern = PAT_BRICKS if rng.random() < 0.5 else PAT_NOISE
        freq = 1 / 0.08 if pattern == PAT_BRICKS else 2.0
        mat = material(rng, c, c * 0.5, freq, 1.5, 0.3, pattern)
        _upright_box(builder, street, s, f, length, rng.uniform(0.2, 0.4), rng.uniform(0.8, 2.5), SEM_WALL, mat)
    else:
        green = np.array([0.07, 0.16, 0.05]) * rng.uniform(0.7, 1.4)
        mat = material(rng, green * 0.3, green * 1.6, rng.uniform(2, 4), 3.0, 0.45)
        _upright_box(builder, street, s, f, length, rng.uniform(0.6, 1.2), rng.uniform(0.8, 2.0),
                     SEM_VEGETATION, mat)  # fmt: skip


def add_street_furniture(rng: np.random.Generator, builder: PrimitiveBuilder, street: Street,
                         taken: list[np.ndarray]) -> None:  # fmt: skip
    """Poles near the curbs, trees and bushes on the sidewalks and verges, kept clear of ``taken``."""
    up = street.rot[:, 1]
    road_l, road_r = street.road
    walk_l, walk_r = street.walks
    grey = material(rng, np.full(3, 0.35), np.full(3, 0.5), 3.0, 1.0, 0.4)
    for side, curb, walk in ((-1, road_l, walk_l), (1, road_r, walk_r)):
        f = rng.uniform(-30, 0)
        while f < 110:  # poles
            f += rng.uniform(10, 35)
            s, radius, height = curb + side * rng.uniform(0.3, 0.7), rng.uniform(0.05, 0.12), rng.uniform(4, 9)
            if _free(street, s, f, 2 * radius, taken):
                base = street.point(s, f)
                centre = base + up * (height - BURY) / 2
                builder.add(KIND_CYLINDER, axis_frame(up, street.rot[:, 0]), centre,
                            np.array([radius, radius, (height + BURY) / 2]), 0, SEM_POLE, grey)  # fmt: skip
        f = rng.uniform(-30, 0)
        while f < 120:  # trees on the sidewalk's outer half or the verge
            f += rng.uniform(8, 30)
            s = walk - side * rng.uniform(0.6, 1.2)
            if rng.random() < 0.6 and _free(street, s, f, 0.6, taken):
                _tree(rng, builder, street, s, f, taken)
        for _ in range(rng.integers(0, 6)):  # bushes just beyond the sidewalk
            s, f = walk + side * rng.uniform(0.5, 3.0), rng.uniform(-20, 100)
            r = rng.uniform(0.5, 1.4)
            if _free(street, s, f, 2 * r, taken):
                green = np.array([0.08, 0.18, 0.05]) * rng.uniform(0.6, 1.4)
                mat = material(rng, green * 0.3, green * 1.7, rng.uniform(2, 5), 3.0, 0.45)
                builder.add(KIND_ELLIPSOID, street.rot, street.point(s, f) + up * 0.3 * r,
                            np.array([r, 0.8 * r, r * rng.uniform(0.8, 1.6)]), 0, SEM_VEGETATION, mat)  # fmt: skip


def _free(street: Street, s: float, f: float, size: float, taken: list[np.ndarray]) -> bool:
    base = street.point(s, f)
    box = np.array([1.0, size, size, base[0], base[1], base[2], 0.0])
    return is_free(footprint(box, 0.2), taken)


def _tree(rng: np.random.Generator, builder: PrimitiveBuilder, street: Street, s: float, f: float,
          taken: list[np.ndarray]) -> None:  # fmt: skip
    """A trunk and two or three overlapping noisy crown blobs (blobs over a labelled object are left out)."""
    up = street.rot[:, 1]
    base = street.point(s, f)
    trunk_h, radius = rng.uniform(2.0, 4.0), rng.uniform(0.12, 0.25)
    bark = material(rng, np.array([0.12, 0.09, 0.06]), np.array([0.3, 0.24, 0.17]), 4.0, 2.0, 0.4)
    builder.add(KIND_CYLINDER, axis_frame(up, street.rot[:, 0]), base + up * (trunk_h - BURY) / 2,
                np.array([radius, radius, (trunk_h + BURY) / 2]), 0, SEM_VEGETATION, bark)  # fmt: skip
    leaves_c = np.array([0.06, 0.15, 0.04]) * rng.uniform(0.7, 1.5)
    leaves = material(rng, leaves_c * 0.25, leaves_c * 1.8, rng.uniform(1.5, 3.0), 3.5, 0.5,
                      PAT_CHECKER if rng.random() < 0.1 else PAT_NOISE)  # fmt: skip
    crown = rng.uniform(1.2, 2.8)
    for _ in range(rng.integers(2, 4)):
        offset = rng.normal(0, 0.35 * crown, 3) * np.array([1, 0.4, 1])
        centre = base + up * (trunk_h + 0.6 * crown) + street.rot @ offset
        half = crown * rng.uniform(0.7, 1.0, 3)
        box = np.array([1.0, 2 * half[0], 2 * half[2], centre[0], centre[1], centre[2], street.heading_ry(0)])
        if is_free(footprint(box, 0.2), taken):
            builder.add(KIND_ELLIPSOID, street.rot, centre, half, 0, SEM_VEGETATION, leaves)
