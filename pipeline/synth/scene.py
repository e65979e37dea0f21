"""Random street scenes: the ground plane and street layout, and the labelled objects placed on it.

World frame = the rect camera frame (x right, y down, z forward, metres; camera 0 at the origin).
The ground is a plane ``camera_height`` below the camera, tilted by a small per-frame pitch and roll;
its local frame is the *street frame*: ``s`` lateral (right), ``f`` along the street, ``n`` up.
Lanes, parking strips, sidewalks and terrain are strips of ``s`` (see :mod:`.textures`).

Labelled objects (Car, Van, Truck, Pedestrian, Cyclist) stand upright (KITTI boxes have no pitch or
roll) with the bottom centre of their box on the plane; a candidate whose bird's-eye footprint
overlaps an earlier one (with a margin) is rejected, so no two objects interpenetrate. Background
clutter is added by :mod:`.background`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pipeline.geometry.boxes import bev_corners
from pipeline.synth import shapes
from pipeline.synth.camera import Lighting
from pipeline.synth.config import SynthConfig
from pipeline.synth.primitives import KIND_PLANE, N_MAT, PrimitiveBuilder, Primitives
from pipeline.synth.textures import N_GROUND, PAT_GROUND

LABEL_CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Cyclist")
_BUILDERS: dict[str, Callable[[np.random.Generator], list[shapes.Part]]] = {
    "Car": shapes.car, "Van": shapes.van, "Truck": shapes.truck, "Pedestrian": shapes.pedestrian,
    "Cyclist": shapes.cyclist,
}  # fmt: skip
BEV_MARGIN = 0.25  # metres of free space kept around every object footprint


@dataclass
class SceneObject:
    """A labelled-class object: ``id`` (>= 1, the instance id in maps and ``Primitives.obj``), KITTI
    class ``cls``, camera ``box`` (7,) ``(h, w, l, x, y, z, ry)`` rect frame, and ``labelled`` (False for
    traffic placed behind the camera, which no label can describe)."""

    id: int
    cls: str
    box: np.ndarray
    labelled: bool = True


@dataclass
class Street:
    """The ground plane and its layout. ``rot`` (3, 3) columns = (lateral, up, forward) unit vectors in
    the world, ``origin`` (3,) the ground point below the camera, ``layout`` (N_GROUND,) the texture row
    (:data:`~.textures.GROUND_FIELDS`)."""

    rot: np.ndarray
    origin: np.ndarray
    layout: np.ndarray

    def point(self, s: float, f: float) -> np.ndarray:
        """(3,) world point on the ground at lateral ``s`` and forward ``f`` (metres)."""
        return self.origin + s * self.rot[:, 0] + f * self.rot[:, 2]

    def heading_ry(self, psi: float) -> float:
        """KITTI ``ry`` (rad) of an upright object heading at ``psi`` rad from the street direction
        (positive towards +lateral)."""
        h = np.cos(psi) * self.rot[:, 2] + np.sin(psi) * self.rot[:, 0]
        return float(np.arctan2(-h[2], h[0]))

    def plane(self) -> np.ndarray:
        """(4,) ``(a, b, c, d)`` of the ground plane in the rect frame, unit normal pointing up."""
        n = self.rot[:, 1]
        return np.array([*n, -float(n @ self.origin)])

    @property
    def lanes(self) -> tuple[float, float]:
        return float(self.layout[18]), float(self.layout[19])

    @property
    def road(self) -> tuple[float, float]:
        return float(self.layout[0]), float(self.layout[1])

    @property
    def walks(self) -> tuple[float, float]:
        """Outer edges (lateral, metres) of the left and right sidewalks."""
        return float(self.layout[0] - self.layout[2]), float(self.layout[1] + self.layout[3])


@dataclass
class Scene:
    """Everything needed to render a frame: primitives, street, objects, lighting, exposure gain, and the
    BEV footprints (4, 2) ``(x, z)`` of the placed objects (grown by :data:`BEV_MARGIN`)."""

    prims: Primitives
    street: Street
    objects: list[SceneObject]
    light: Lighting
    exposure: float
    footprints: list[np.ndarray] = field(default_factory=list)


def contact_shadows(street: Street, objects: list[SceneObject]) -> np.ndarray:
    """(M, 6) ground-plane footprints of the objects for :func:`~.camera.contact_shadow`: centre (lateral,
    forward), unit heading (lateral, forward), half length, half width (metres)."""
    rows = []
    for obj in objects:
        _, w, length, x, y, z, ry = obj.box
        local = street.rot.T @ (np.array([x, y, z]) - street.origin)
        head = street.rot.T @ np.array([np.cos(ry), 0.0, -np.sin(ry)])
        hs, hf = head[0], head[2]
        norm = np.hypot(hs, hf)
        rows.append([local[0], local[2], hs / norm, hf / norm, length / 2, w / 2])
    return np.array(rows, np.float64).reshape(-1, 6)


def _rot_x(a: float) -> np.ndarray:
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _rot_z(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _rot_y(a: float) -> np.ndarray:
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def sample_street(rng: np.random.Generator, config: SynthConfig) -> Street:
    """Ground tilt, camera height, road yaw and the lane / parking / sidewalk layout."""
    pitch = np.deg2rad(np.clip(rng.normal(0, config.ground_pitch_std_deg), -2.5, 2.5))
    roll = np.deg2rad(np.clip(rng.normal(0, config.ground_roll_std_deg), -1.5, 1.5))
    yaw = np.deg2rad(rng.normal(0, 1.5))
    frame = _rot_x(pitch) @ _rot_z(roll) @ _rot_y(yaw)
    rot = np.column_stack([frame[:, 0], -frame[:, 1], frame[:, 2]])  # lateral, up, forward
    height = config.camera_height + rng.normal(0, 0.03)
    origin = -height * rot[:, 1]
    lane = rng.uniform(3.0, 3.6)
    lanes_lo = -(lane / 2 + rng.integers(1, 4) * lane)
    lanes_hi = lane / 2 + rng.integers(0, 2) * lane
    park_l = rng.choice([0.0, rng.uniform(2.0, 2.5)], p=[0.6, 0.4])
    park_r = rng.choice([0.0, rng.uniform(2.0, 2.5)], p=[0.3, 0.7])
    layout = np.zeros(N_GROUND)
    grey = rng.uniform(0.16, 0.3)
    walk = rng.uniform(0.3, 0.5) * np.array([1.0, 0.97, 0.92]) * rng.uniform(0.9, 1.1, 3)
    terrain = np.array([0.16, 0.22, 0.07]) * rng.uniform(0.7, 1.3) * rng.uniform(0.85, 1.15, 3)
    layout[:7] = lanes_lo - park_l, lanes_hi + park_r, rng.uniform(1.6, 4.0), rng.uniform(1.6, 4.0), lane, 3.0, 9.0
    layout[7:10] = grey * rng.uniform(0.95, 1.05, 3)
    layout[10:13], layout[13:16] = walk, terrain
    layout[16], layout[17] = rng.integers(0, 2**31 - 1), float(rng.random() < 0.8)
    layout[18], layout[19] = lanes_lo, lanes_hi
    return Street(rot, origin, layout)


def add_ground(builder: PrimitiveBuilder, street: Street) -> None:
    """The ground plane primitive (local y = up normal, local x = lateral, z = forward)."""
    mat = np.zeros(N_MAT)
    mat[6] = PAT_GROUND
    builder.add(KIND_PLANE, street.rot, street.origin, np.ones(3), 0, 0, mat)


def object_frame(ry: float) -> np.ndarray:
    """(3, 3) object frame -> rect rotation, columns = the heading ``a``, up ``u`` and width ``b`` axes."""
    return np.array([[np.cos(ry), 0, np.sin(ry)], [0, -1.0, 0], [-np.sin(ry), 0, np.cos(ry)]])


def add_parts(builder: PrimitiveBuilder, parts: list[shapes.Part], base: np.ndarray, ry: float, obj: int) -> None:
    """Add object-frame ``parts`` to the scene with the object's bottom centre at world ``base``."""
    m = object_frame(ry)
    for p in parts:
        builder.add(p.kind, m @ p.rot, base + m @ p.centre, p.half, obj, p.sem, p.mat)


def _overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex BEV polygons (4, 2)."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def footprint(box: np.ndarray, margin: float) -> np.ndarray:
    """(4, 2) BEV polygon ``(x, z)`` of a camera box grown by ``margin`` metres on each side."""
    grown = np.array(box, float)
    grown[1:3] += 2 * margin
    return bev_corners(grown[None])[0]


def is_free(poly: np.ndarray, taken: list[np.ndarray]) -> bool:
    """True when the BEV polygon overlaps none of ``taken``."""
    return not any(_overlaps(poly, other) for other in taken)


def _lateral_and_heading(rng: np.random.Generator, cls: str, street: Street) -> tuple[float, float, bool]:
    """A lateral position (m), heading (rad from the street direction) typical for the class, and whether
    the object is parked in a parking strip."""
    lo, hi = street.lanes
    road_l, road_r = street.road
    walk_l, walk_r = street.walks
    lane = float(street.layout[4])
    u = rng.random()
    if cls in ("Car", "Van", "Truck"):
        if u < 0.1 and cls != "Truck":  # turning or parked at an angle
            return rng.uniform(road_l + 1.0, road_r - 1.0), rng.uniform(-np.pi, np.pi), False
        if u < 0.55 and (road_r - hi > 1.5 or lo - road_l > 1.5):  # parked in a parking strip
            right = road_r - hi > 1.5 and (lo - road_l <= 1.5 or rng.random() < 0.6)
            s = (hi + road_r) / 2 if right else (road_l + lo) / 2
            psi = (0.0 if rng.random() < 0.8 else np.pi) + rng.normal(0, 0.03)
            return s + rng.normal(0, 0.15), psi, True
        n_lanes = round((hi - lo) / lane)
        k = rng.integers(n_lanes)
        s = lo + (k + 0.5) * lane + rng.normal(0, 0.2)
        oncoming = s < -lane / 2 and rng.random() < 0.75
        return s, (np.pi if oncoming else 0.0) + rng.normal(0, 0.04), False
    if cls == "Pedestrian":
        if u < 0.2:  # crossing the road
            return rng.uniform(road_l, road_r), rng.uniform(-np.pi, np.pi), False
        if rng.random() < 0.5:
            return rng.uniform(walk_l + 0.6, road_l - 0.4), rng.uniform(-np.pi, np.pi), False
        return rng.uniform(road_r + 0.4, walk_r - 0.6), rng.uniform(-np.pi, np.pi), False
    # Cyclist: near the lane edges or in the street
    if u < 0.15:
        return rng.uniform(road_l + 1, road_r - 1), rng.uniform(-np.pi, np.pi), False
    if u < 0.65:
        return hi - 0.7 + rng.normal(0, 0.2), rng.normal(0, 0.05), False
    return lo + 0.7 + rng.normal(0, 0.2), np.pi + rng.normal(0, 0.05), False


def place_objects(
    rng: np.random.Generator, config: SynthConfig, builder: PrimitiveBuilder, street: Street,
    half_fov: float, near_cars: int = 0,
) -> tuple[list[SceneObject], list[np.ndarray]]:
    """Sample class counts, then place each object (up to 30 tries) in view, on the ground, free of others.

    ``half_fov`` (rad): objects are kept whose bottom centre lies within this azimuth plus 8 degrees, so
    some are truncated by the image border. Parked cars often close up to an earlier parked car (rows of
    parked cars occlude each other, as in KITTI). ``near_cars`` more labelled cars are tried last, at a
    forward distance uniform in ``[config.min_distance, config.near_distance]`` m; with ``near_cars=0``
    the random stream, and so the scene, is the same as without them. Returns the objects and their BEV
    footprints.
    """
    counts = {
        cls: int(rng.integers(getattr(config, f"{name}_min"), getattr(config, f"{name}_max") + 1))
        for cls, name in zip(LABEL_CLASSES, ("cars", "vans", "trucks", "pedestrians", "cyclists"))
    }
    order = [cls for cls in LABEL_CLASSES for _ in range(counts[cls])]
    order += ["Car"] * int(rng.integers(0, 3))  # traffic behind the camera (LiDAR only, unlabelled)
    n_labelled = sum(counts.values())
    n_behind = len(order) - n_labelled
    order += ["Car"] * near_cars
    objects: list[SceneObject] = []
    taken: list[np.ndarray] = []
    parked: list[tuple[float, float, float]] = []  # free ends of parked cars: (lateral, forward, direction)
    for n, cls in enumerate(order):
        behind = n_labelled <= n < n_labelled + n_behind
        near = n >= n_labelled + n_behind
        far = config.near_distance if near else config.max_distance
        parts, dims = shapes.normalise(_BUILDERS[cls](rng))
        for _ in range(30):
            s, psi, is_parked = _lateral_and_heading(rng, cls, street)
            f = rng.uniform(-40.0, -6.0) if behind else rng.uniform(config.min_distance, far)
            row = [p for p in parked if np.sign(p[0]) == np.sign(s)]
            if is_parked and row and not behind and not near and rng.random() < 0.7:  # close up to a parked car
                end = row[rng.integers(len(row))]
                f = end[1] + end[2] * (dims[2] / 2 + rng.uniform(0.5, 2.5))
            base = street.point(s, f)
            ry = street.heading_ry(psi)
            box = np.array([*dims, *base, ry])
            if not behind and abs(np.arctan2(base[0], base[2])) > half_fov + np.deg2rad(8):
                continue
            poly = footprint(box, BEV_MARGIN)
            if not behind and np.min(poly[:, 1]) < 1.0:  # keep every object clear of the camera
                continue
            if is_free(poly, taken):
                obj = SceneObject(len(objects) + 1, cls, box, labelled=not behind)
                add_parts(builder, parts, base, ry, obj.id)
                objects.append(obj)
                taken.append(poly)
                if is_parked and not behind:
                    parked += [(s, f - dims[2] / 2, -1.0), (s, f + dims[2] / 2, 1.0)]
                break
    return objects, taken
