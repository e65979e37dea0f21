"""Parameters of the synthetic KITTI-format world: :class:`SynthConfig`, one frozen dataclass.

Every knob has a default chosen to give KITTI-like frames; lengths are metres, angles degrees, pixel
thresholds are pixels *of a scale-1 (KITTI-size) image* and are multiplied by ``scale`` internally,
so the same physical objects get labels whatever the render resolution (see :mod:`.labels`).
A frame depends only on ``(seed, index)`` and the scene/render knobs, never on the split sizes, except
that ``train_near_cars`` adds cars to the train frames (``index < n_train``) alone.
"""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class SynthConfig:
    """Synthetic dataset parameters (all scalars, so a params section maps onto it one to one).

    Dataset
      seed: master seed; frame ``i`` is generated from ``(seed, i)`` alone.
      n_train, n_val: frames of ``training/`` (train first, then val, ids 000000..).
      n_test: frames of ``testing/`` (no labels); they use scene indices after the training frames.
      scale: resolution scale; images are ``round(scale * KITTI size)`` and P0..P3 are scaled by it
        (1.0 = KITTI size, about 1242 x 375; 0.5 for a quick CPU profile).

    Objects per frame (uniform integer ranges, inclusive)
      cars_min/max, vans_min/max, trucks_min/max, pedestrians_min/max, cyclists_min/max.
      min_distance / max_distance: range of the forward distance (m) of placed objects.
      train_near_cars: extra labelled cars tried in every train frame (not val or test), at a forward
        distance uniform in ``[min_distance, near_distance]`` m: near, large-disparity cars are rare under
        the uniform distance (about 15 of 800 train cars at >= 40 px disparity at scale 0.5), so the stereo
        network sees few; val keeps the natural distribution, frame for frame.

    Labelling (KITTI conventions, see :mod:`.labels`)
      label_max_distance: objects farther (m, rect-frame z) become DontCare.
      min_height_px: objects whose 2D box is lower than this (scale-1 pixels) become DontCare.
      min_visible_fraction: objects with less of their in-image silhouette visible become DontCare.
      visible_full / visible_partly: visible-fraction thresholds of occlusion levels 0 and 1
        (below ``visible_partly``: level 2).

    Scene
      ground_pitch_std_deg / ground_roll_std_deg: per-frame tilt of the ground plane.
      camera_height: mean height (m) of the rect camera frame above the road.

    Sensors
      lidar_azimuth_step_deg: horizontal step of the 64-beam sweep (HDL-64E datasheet: 0.08-0.09; KITTI's
        recorded scans, about 120k points, correspond to about 0.17).
      lidar_fov_deg: horizontal field of the sweep, centred on the forward axis (360 = KITTI).
      lidar_max_range: returns beyond this range (m) are dropped.
      lidar_range_noise: Gaussian range noise sigma (m).
      lidar_dropout: probability that a return is lost (grazing and dark surfaces lose more).
      image_noise: sensor noise sigma in 8-bit grey levels.
      exposure_jitter: relative gain difference between the cameras is uniform in +-this.
      blur_sigma: optical blur (Gaussian sigma, pixels of the rendered image).
    """

    seed: int = 0
    n_train: int = 100
    n_val: int = 50
    n_test: int = 0
    scale: float = 1.0

    cars_min: int = 2
    cars_max: int = 10
    vans_min: int = 0
    vans_max: int = 2
    trucks_min: int = 0
    trucks_max: int = 1
    pedestrians_min: int = 0
    pedestrians_max: int = 6
    cyclists_min: int = 0
    cyclists_max: int = 3
    min_distance: float = 4.0
    max_distance: float = 75.0
    train_near_cars: int = 0
    near_distance: float = 8.0

    label_max_distance: float = 70.0
    min_height_px: float = 20.0
    min_visible_fraction: float = 0.1
    visible_full: float = 0.9
    visible_partly: float = 0.5

    ground_pitch_std_deg: float = 0.8
    ground_roll_std_deg: float = 0.4
    camera_height: float = 1.65

    lidar_azimuth_step_deg: float = 0.09
    lidar_fov_deg: float = 360.0
    lidar_max_range: float = 120.0
    lidar_range_noise: float = 0.02
    lidar_dropout: float = 0.05
    image_noise: float = 2.0
    exposure_jitter: float = 0.04
    blur_sigma: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"SynthConfig.{f.name} must be a number, got {value!r}")  # noqa: TRY004
            if value < 0:
                raise ValueError(f"SynthConfig.{f.name} must be >= 0, got {value}")
        if self.scale <= 0 or self.scale > 2:
            raise ValueError(f"SynthConfig.scale must be in (0, 2], got {self.scale}")
        for name in ("cars", "vans", "trucks", "pedestrians", "cyclists"):
            lo, hi = getattr(self, f"{name}_min"), getattr(self, f"{name}_max")
            if lo > hi:
                raise ValueError(f"SynthConfig.{name}_min ({lo}) exceeds {name}_max ({hi})")
        if not 1.0 <= self.min_distance < self.max_distance:
            raise ValueError(
                f"SynthConfig needs 1 <= min_distance < max_distance, got {self.min_distance}, "
                f"{self.max_distance}"
            )
        if not 0 < self.visible_partly <= self.visible_full <= 1:
            raise ValueError("SynthConfig needs 0 < visible_partly <= visible_full <= 1")
        if not 0 < self.lidar_azimuth_step_deg <= 1 or not 0 < self.lidar_fov_deg <= 360:
            raise ValueError("SynthConfig lidar_azimuth_step_deg must be in (0, 1] and lidar_fov_deg in (0, 360]")
        if not self.min_distance < self.near_distance <= self.max_distance:
            raise ValueError(
                f"SynthConfig needs min_distance < near_distance <= max_distance, got {self.near_distance}"
            )
        if self.lidar_dropout >= 1:
            raise ValueError(f"SynthConfig.lidar_dropout must be < 1, got {self.lidar_dropout}")

    @property
    def n_training(self) -> int:
        """Frames in ``training/`` (train + val)."""
        return self.n_train + self.n_val
