"""One synthetic frame: :func:`render_frame` builds a scene and renders both cameras, the LiDAR and the
labels. Pure computation (no I/O), deterministic in ``(config.seed, index)``.

Random streams (``numpy.random.SeedSequence(seed, spawn_key=(index, stream))``): 0 rig, 1 scene,
2 image noise, 3 LiDAR noise -- so a frame never depends on other frames, the split sizes or the
number of worker processes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.calibration import Calibration
from pipeline.kitti.labels import Labels
from pipeline.synth import background
from pipeline.synth import scene as scene_mod
from pipeline.synth.camera import Lighting, expose, render_view, sample_rig
from pipeline.synth.config import SynthConfig
from pipeline.synth.labels import LabelInfo, make_labels
from pipeline.synth.lidar import LidarPose, SweepGrid, scan
from pipeline.synth.primitives import PrimitiveBuilder
from pipeline.synth.raycast import PinholeCamera
from pipeline.synth.scene import Scene


@dataclass
class SynthFrame:
    """A rendered frame.

    Written to the KITTI layout: ``calib``; ``image_2`` / ``image_3`` (H, W, 3) uint8 RGB (left/right);
    ``velodyne`` (N, 4) float32 ``(x, y, z, intensity)`` velo frame; ``labels`` (KITTI label table of
    the left image); ``plane`` (4,) ground plane ``(a, b, c, d)`` rect frame, normal up; ``semantic``
    (H, W) uint8 Cityscapes train ids of the left image.

    Extra ground truth (not written): ``instance`` (H, W) uint16 scene-object ids of the left image;
    ``depth_2`` / ``depth_3`` (H, W) float32 projective depth of each view (m, 0 = sky);
    ``lidar_instance`` (N,) int32 object id per point; ``scene`` (objects with their boxes, the
    primitives); ``label_info`` (object id, visible fraction, visible box per label row).
    """

    index: int
    calib: Calibration
    image_2: np.ndarray
    image_3: np.ndarray
    velodyne: np.ndarray
    labels: Labels
    plane: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    depth_2: np.ndarray
    depth_3: np.ndarray
    lidar_instance: np.ndarray
    scene: Scene
    label_info: LabelInfo


def frame_rng(config: SynthConfig, index: int, stream: int) -> np.random.Generator:
    """The random generator of one stream of one frame."""
    return np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(index, stream)))


def near_cars_of(config: SynthConfig, index: int) -> int:
    """Extra near cars of frame ``index``: ``config.train_near_cars`` in the train frames, else 0."""
    count = config.train_near_cars
    if isinstance(count, bool) or int(count) != count:
        raise ValueError(f"data.synth.train_near_cars must be a whole number of cars, got {count!r}")
    return int(count) if 0 <= index < config.n_train else 0


def build_scene(config: SynthConfig, rng: np.random.Generator, half_fov: float, near_cars: int = 0) -> Scene:
    """Street, labelled objects and background clutter, lighting and exposure of one frame; objects are
    placed around the camera's horizontal half field of view ``half_fov`` (rad), ``near_cars`` extra cars
    near the camera (see :func:`.scene.place_objects`)."""
    street = scene_mod.sample_street(rng, config)
    builder = PrimitiveBuilder()
    scene_mod.add_ground(builder, street)
    objects, taken = scene_mod.place_objects(rng, config, builder, street, half_fov, near_cars)
    background.add_buildings(rng, builder, street)
    background.add_street_furniture(rng, builder, street, taken)
    el, az = np.deg2rad(rng.uniform(15, 65)), rng.uniform(0, 2 * np.pi)
    sun = np.array([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)])
    k = rng.uniform(0.85, 1.2)
    sky = np.array([0.78 * k, 0.84 * k, 0.9 * k, 0.35 * k, 0.5 * k, 0.85 * k, rng.integers(0, 2**31 - 1)])
    light = Lighting(sun, sky, scene_mod.contact_shadows(street, objects))
    return Scene(builder.build(), street, objects, light, float(rng.uniform(0.85, 1.2)), taken)


def render_frame(config: SynthConfig, index: int) -> SynthFrame:
    """Render frame ``index`` of the dataset described by ``config`` (no I/O)."""
    if index < 0:
        raise ValueError(f"frame index must be >= 0, got {index}")
    rig = sample_rig(frame_rng(config, index, 0), config.scale)
    calib = rig.calib
    left = PinholeCamera.from_projection(calib.P2, rig.width, rig.height)
    right = PinholeCamera.from_projection(calib.P3, rig.width, rig.height)
    scene = build_scene(config, frame_rng(config, index, 1), rig.half_fov, near_cars_of(config, index))
    ground = scene.street.layout
    view_2 = render_view(scene.prims, ground, scene.light, left)
    view_3 = render_view(scene.prims, ground, scene.light, right)
    noise_rng = frame_rng(config, index, 2)
    gain_3 = scene.exposure * (1 + noise_rng.uniform(-config.exposure_jitter, config.exposure_jitter))
    image_2 = expose(view_2.radiance, scene.exposure, config.blur_sigma, config.image_noise, noise_rng)
    image_3 = expose(view_3.radiance, gain_3, config.blur_sigma, config.image_noise, noise_rng)
    labels, info = make_labels(scene, left, view_2.instance, config)
    grid = SweepGrid.hdl64(config.lidar_azimuth_step_deg, config.lidar_fov_deg)
    sweep = scan(scene.prims, ground, LidarPose.from_calib(calib), grid, frame_rng(config, index, 3),
                 config.lidar_max_range, config.lidar_range_noise, config.lidar_dropout)  # fmt: skip
    return SynthFrame(
        index=index, calib=calib, image_2=image_2, image_3=image_3, velodyne=sweep.points, labels=labels,
        plane=scene.street.plane(), semantic=view_2.semantic, instance=view_2.instance,
        depth_2=view_2.depth, depth_3=view_3.depth, lidar_instance=sweep.instance, scene=scene,
        label_info=info,
    )  # fmt: skip
