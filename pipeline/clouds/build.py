"""The point cloud the detector sees (paper Sec. III-A, III-D): foreground points plus ground-plane points.

Per frame:

1. Stereo: disparity -> rect-frame points by Eq. 1 with the frame's P2 and P2/P3 baseline
   (:func:`pipeline.geometry.points.disparity_to_points`; fused kernel :func:`.kernels.stereo_points`),
   fourth channel the stereo confidence in [0, 1]. Pixels below ``min_disparity`` or deeper than
   ``max_depth`` give no point. LiDAR (``source="lidar"``): the frame's scan in the rect frame, kept
   where it projects into the left image with positive depth, fourth channel 1 or the reflectance.
   The decomposition rows of the detection gap: ``source="depth"`` takes the disparity of the completed
   ground-truth depth (``depth_gt``: f_u b / IP-Basic depth) with confidence 1 -- a perfect stereo
   network, the same masks and ground points; ``source="sgbm"`` takes OpenCV's StereoSGBM store
   (:mod:`pipeline.eval.sgbm_store`: its disparity, confidence 1 where it matched, 0 where filled).
2. Points outside PointRCNN's area scope (x [-40, 40], y [-1, 3], z [0, 70.4] m by default) are dropped.
3. Foreground: points of pixels whose test-time mask instance has one of the group's classes or a type
   the detector trains as one of them (Van as Car, Person_sitting as Pedestrian: PointRCNN's
   INCLUDE_SIMILAR_TYPE, :data:`pipeline.classes.SIMILAR_TYPE`), so a van's boxes train on its
   points, and a car the masks call a van keeps its points.
4. Ground plane, as 3DOP does for stereo: RANSAC on the points of the road region -- the ``road`` map
   when the masks store has one (external Cityscapes label maps), otherwise the background pixels
   below the horizon of the nominal plane (camera ``camera_height`` m above a level road) -- limited to
   points within ``prior_band`` m of the nominal plane and at most ``fit_max_depth`` deep, subsampled
   to ``max_fit_points``; least-squares refit on the inliers. The fit *falls back* to the nominal plane
   (a counted event, ``plane_fallback``) when there are fewer than ``min_inliers`` inliers or the normal
   is tilted more than ``max_tilt_deg`` from the nominal one -- e.g. a frame with no valid disparity.
5. Background points within ``ground_tau`` m of the plane are kept as ground; other background goes.

Two options refine a disparity source's map before step 1, both off by default and never part of the
method's rows (each measured as a row of its own): ``min_confidence`` drops the foreground pixels whose
confidence is below it (no point), and ``instance_fit="plane"`` replaces the disparity of each foreground
instance's valid pixels by a robust plane fit in disparity over the instance (:func:`fit_instance_planes`:
a planar surface's disparity is linear in (u, v), so a fit removes the spread inside an object, not its
offset along the ray).

A frame can end with no points (no valid disparity, nothing in scope): it is written as an empty cloud
and counted (``empty_frames`` in the measurements); the detector sees an empty scene, never a crash.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.classes import foreground_classes
from pipeline.clouds import kernels
from pipeline.clouds.metrics import frame_measurements
from pipeline.framewise import map_frames
from pipeline.geometry.frames import rect_to_image, stereo_baseline
from pipeline.geometry.planes import nominal_plane, plane_angle_deg, ransac_plane
from pipeline.kitti.calib import Calibration
from pipeline.kitti.labels import columns_to_labels
from pipeline.store import (
    CLOUDS,
    DEFAULT_SHARD_BYTES,
    DEPTH_GT,
    DISPARITY,
    FRAMES,
    MASKS,
    SplitReader,
    StoreError,
    StoreReader,
    StoreSchema,
)

REGIONS = ("auto", "road", "below_horizon")
LIDAR_CHANNELS = ("one", "reflectance")
NOISE_STREAM = 7  # seed stream of the disparity noise (apart from the frames' subsampling seeds)
SOURCES = ("stereo", "lidar", "depth", "sgbm")
#: the noise models of ``source="depth"`` (the depth-error budget): none, independent Gaussian per pixel,
#: or one Gaussian offset per test-time mask instance (background pixels untouched)
NOISE_MODELS = ("none", "pixel", "object")
#: the sources whose points come from a disparity map (Eq. 1); ``lidar`` takes the scan
DISPARITY_SOURCES = ("stereo", "depth", "sgbm")
#: the per-object disparity fits of ``instance_fit``: none, or a robust plane d = a u + b v + c per instance
INSTANCE_FITS = ("none", "plane")
TUKEY_C = 4.685  # Tukey's biweight constant, in units of the residuals' robust scale
MIN_SCALE_PX = 0.05  # px; the robust scale's floor (an exact plane has zero residuals)


def source_schema(source: str) -> StoreSchema:
    """The schema of the store a disparity source's points come from: ``depth_gt`` for ``depth``, else
    ``disparity``."""
    return DEPTH_GT if source == "depth" else DISPARITY


@dataclass(frozen=True)
class CloudParams:
    """Knobs of the cloud construction (units: metres, pixels of disparity, degrees); values in conf/clouds/."""

    min_disparity: float
    max_depth: float
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    z_range: tuple[float, float]
    ground_tau: float
    camera_height: float
    region: str
    horizon_margin_px: float
    prior_band: float
    fit_max_depth: float
    max_fit_points: int
    ransac_threshold: float
    ransac_iterations: int
    min_inliers: int
    max_tilt_deg: float

    def __post_init__(self) -> None:
        for name in ("x_range", "y_range", "z_range"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.region not in REGIONS:
            raise ValueError(f"clouds region must be one of {REGIONS}, got {self.region!r}")
        if not (self.min_disparity > 0 and self.max_depth > 0 and self.ground_tau >= 0):
            raise ValueError("min_disparity and max_depth must be > 0 and ground_tau >= 0")

    def scope(self) -> np.ndarray:
        return np.array([*self.x_range, *self.y_range, *self.z_range], dtype=np.float64)


@dataclass(frozen=True)
class CloudsConfig(CloudParams):
    """Params section ``clouds``: where the points come from, and the construction knobs."""

    source: str  # stereo (the network) | lidar (the scans: upper bound) | depth (completed GT depth) | sgbm
    lidar_channel: str  # source=lidar: 4th channel 1 (one) or the reflectance
    depth_noise: str  # source=depth: none | pixel (Gaussian per pixel) | object (one Gaussian offset per instance)
    depth_noise_px: float  # px; the noise's standard deviation in disparity
    min_confidence: float  # disparity sources: foreground pixels of lower confidence give no point (0: all kept)
    instance_fit: str  # disparity sources: none | plane (a robust plane in disparity per foreground instance)
    instance_fit_min_pixels: int  # instances with fewer valid pixels keep their disparity

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.source not in SOURCES:
            raise ValueError(f"clouds source must be one of {SOURCES}, got {self.source!r}")
        if self.depth_noise not in NOISE_MODELS:
            raise ValueError(f"clouds depth_noise must be one of {NOISE_MODELS}, got {self.depth_noise!r}")
        if self.depth_noise != "none" and (self.source != "depth" or not self.depth_noise_px > 0):
            raise ValueError("clouds depth_noise adds noise to the GT disparity: it needs source=depth and "
                             f"depth_noise_px > 0, got source={self.source!r}, depth_noise_px={self.depth_noise_px}")  # fmt: skip
        if self.lidar_channel not in LIDAR_CHANNELS:
            raise ValueError(f"clouds lidar_channel must be one of {LIDAR_CHANNELS}, got {self.lidar_channel!r}")
        if self.instance_fit not in INSTANCE_FITS:
            raise ValueError(f"clouds instance_fit must be one of {INSTANCE_FITS}, got {self.instance_fit!r}")
        if not 0.0 <= self.min_confidence <= 1.0 or self.instance_fit_min_pixels < 3:
            raise ValueError("clouds min_confidence must lie in [0, 1] and instance_fit_min_pixels be >= 3, got "
                             f"{self.min_confidence}, {self.instance_fit_min_pixels}")  # fmt: skip
        if self.refines() and self.source not in DISPARITY_SOURCES:
            raise ValueError(f"clouds min_confidence and instance_fit refine a disparity map: source {self.source!r} "
                             f"has none (one of {DISPARITY_SOURCES})")  # fmt: skip

    def refines(self) -> bool:
        """Whether a refinement option (``min_confidence`` > 0 or an ``instance_fit``) is on."""
        return self.min_confidence > 0 or self.instance_fit != "none"

    def refinement(self) -> dict[str, Any]:
        """The refinement options as the clouds store's ``refinement`` attribute (empty when off)."""
        if not self.refines():
            return {}
        return {"min_confidence": self.min_confidence, "instance_fit": self.instance_fit,
                "instance_fit_min_pixels": self.instance_fit_min_pixels}  # fmt: skip

    def construction(self) -> dict[str, Any]:
        """The :class:`CloudParams` knobs as a JSON-compatible dict (the clouds store's ``params`` attribute)."""
        return {f.name: list(v) if isinstance(v, tuple) else v for f in fields(CloudParams)
                for v in [getattr(self, f.name)]}  # fmt: skip


@dataclass
class FrameCloud:
    """One frame's cloud: ``values`` (M, 4) float32 x, y, z (rect, m) + 4th channel; ``kind`` (M,) uint8
    0 = foreground, 1 = ground; ``plane`` (4,) unit normal up; ``fallback`` True when the nominal plane
    was used; ``fit_points`` RANSAC candidates, ``inliers`` of the fitted plane."""

    values: np.ndarray
    kind: np.ndarray
    plane: np.ndarray
    fallback: bool
    fit_points: int
    inliers: int

    def counts(self) -> np.ndarray:
        fg = int((self.kind == 0).sum())
        return np.array([fg, len(self.kind) - fg, len(self.kind)], np.int64)


def horizon_top_row(P2: np.ndarray, params: CloudParams) -> int:
    """First image row of the below-horizon region: the horizon of a level plane is the row of the
    forward direction, ``v = P2[1, 2] / P2[2, 2]`` (= c_v); ``horizon_margin_px`` moves it down."""
    return int(np.floor(P2[1, 2] / P2[2, 2] + params.horizon_margin_px)) + 1


def use_road(road: np.ndarray | None, params: CloudParams) -> bool:
    """Whether the road region is the masks' ``road`` map (``region`` auto/road and a map exists)."""
    if params.region == "road" and road is None:
        raise ValueError("clouds region 'road' needs a masks store with a road map (masks=external)")
    return road is not None and params.region in ("auto", "road")


def region_mask(instance: np.ndarray, road: np.ndarray | None, P2: np.ndarray, params: CloudParams) -> np.ndarray:
    """(H, W) bool road region of a frame (see the module docstring): ``road`` when given and
    ``params.region`` is ``auto``/``road``, else the pixels of no instance below the nominal horizon
    (:func:`horizon_top_row`)."""
    if use_road(road, params):
        return np.asarray(road, dtype=bool)
    region = instance == 0
    region[: max(min(horizon_top_row(P2, params), region.shape[0]), 0)] = False
    return region


def instance_lookup(types: np.ndarray, store_classes: list[str], classes: list[str]) -> np.ndarray:
    """(K + 1,) bool: True for the instance ids (1..K, 0 = background) whose class is one of ``classes``."""
    wanted = np.array([store_classes[int(t)] in classes for t in types], dtype=bool)
    return np.concatenate([[False], wanted])


def fit_ground(
    values: np.ndarray, cls: np.ndarray, params: CloudParams, seed: int
) -> tuple[np.ndarray, bool, int, int]:
    """RANSAC ground plane from the ``FIT`` points: ``(plane, fallback, candidates, inliers)``."""
    nominal = nominal_plane(params.camera_height)
    cand, n_cand = kernels.gather_fit(values, cls, int(params.max_fit_points))
    if len(cand) < max(params.min_inliers, 3):
        return nominal, True, n_cand, 0
    plane, inliers = ransac_plane(cand, params.ransac_threshold, params.ransac_iterations, seed)
    if inliers < params.min_inliers or plane_angle_deg(plane, nominal) > params.max_tilt_deg:
        return nominal, True, n_cand, inliers
    return plane, False, n_cand, inliers


def _finish(values: np.ndarray, cls: np.ndarray, params: CloudParams, seed: int) -> FrameCloud:
    plane, fallback, n_cand, inliers = fit_ground(values, cls, params, seed)
    kept, kind = kernels.select_points(values, cls, plane, float(params.ground_tau))
    return FrameCloud(kept, kind, plane, fallback, n_cand, inliers)


def stereo_cloud(disparity: np.ndarray, confidence: np.ndarray, instance: np.ndarray, fg_lookup: np.ndarray,
                 road: np.ndarray | None, P2: np.ndarray, baseline: float, params: CloudParams,
                 seed: int = 0) -> FrameCloud:  # fmt: skip
    """The cloud of one frame from its (H, W) disparity (px) and confidence, the (H, W) test-time
    instance map with its (K + 1,) foreground lookup (:func:`instance_lookup`), the optional (H, W) road
    map, P2 (3, 4) and the baseline (m)."""
    nominal = nominal_plane(params.camera_height)
    road_map = np.ascontiguousarray(road, dtype=np.bool_) if use_road(road, params) else np.zeros((1, 1), np.bool_)
    values, cls = kernels.stereo_points(
        np.ascontiguousarray(disparity, dtype=np.float32), np.ascontiguousarray(confidence, dtype=np.float32),
        np.ascontiguousarray(instance, dtype=np.uint16), np.ascontiguousarray(fg_lookup, dtype=np.bool_), road_map,
        horizon_top_row(P2, params), np.ascontiguousarray(P2, dtype=np.float64), float(baseline),
        float(params.min_disparity), float(params.max_depth), params.scope(), nominal, float(params.prior_band),
        float(params.fit_max_depth),
    )  # fmt: skip
    return _finish(values, cls, params, seed)


def lidar_cloud(lidar: np.ndarray, fg: np.ndarray, region: np.ndarray, P2: np.ndarray, params: CloudParams,
                channel: str = "one", seed: int = 0) -> FrameCloud:  # fmt: skip
    """The cloud of one frame from its LiDAR scan (N, 4) (x, y, z rect m, reflectance), filtered like
    a stereo cloud: points that project into the (H, W) image with positive depth; 4th channel 1
    (``channel="one"``) or the reflectance."""
    if channel not in LIDAR_CHANNELS:
        raise ValueError(f"lidar channel must be one of {LIDAR_CHANNELS}, got {channel!r}")
    pts = np.asarray(lidar, dtype=np.float32)
    h, w = fg.shape
    uv, depth = rect_to_image(pts[:, :3], P2)
    with np.errstate(invalid="ignore"):
        u, v = np.round(uv[:, 0]), np.round(uv[:, 1])
        ok = (depth > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h) & (depth <= params.max_depth)
    scope = params.scope()
    p = pts[:, :3]
    ok &= ((p[:, 0] >= scope[0]) & (p[:, 0] <= scope[1]) & (p[:, 1] >= scope[2]) & (p[:, 1] <= scope[3])
           & (p[:, 2] >= scope[4]) & (p[:, 2] <= scope[5]))  # fmt: skip
    idx = np.flatnonzero(ok)
    ui, vi = u[idx].astype(np.int64), v[idx].astype(np.int64)
    values = np.empty((len(idx), 4), np.float32)
    values[:, :3] = p[idx]
    values[:, 3] = 1.0 if channel == "one" else pts[idx, 3]
    nominal = nominal_plane(params.camera_height)
    near = (np.abs(values[:, :3].astype(np.float64) @ nominal[:3] + nominal[3]) <= params.prior_band) & (
        values[:, 2] <= params.fit_max_depth
    )
    cls = np.where(fg[vi, ui], kernels.FG, np.where(region[vi, ui] & near, kernels.FIT, kernels.BG)).astype(np.uint8)
    return _finish(values, cls, params, seed)


def group_foreground(
    instance: np.ndarray, types: np.ndarray, store_classes: list[str], classes: list[str]
) -> np.ndarray:
    """(H, W) bool: pixels of instances whose class (``store_classes[type]``) is a foreground class of the
    group of ``classes`` (:func:`foreground_classes`)."""
    return instance_lookup(types, store_classes, foreground_classes(classes))[instance]


def add_disparity_noise(disparity: np.ndarray, instance: np.ndarray, model: str, sigma_px: float,
                        rng: np.random.Generator) -> np.ndarray:  # fmt: skip
    """(H, W) float32 px: ``disparity`` with Gaussian noise of standard deviation ``sigma_px`` on its valid
    (> 0) pixels -- independent per pixel (``model="pixel"``), or one offset per instance id of the (H, W)
    ``instance`` map shared by all its pixels, background (id 0) untouched (``"object"``). A pixel the
    noise takes to 0 or below stays invalid (0): no point, as for any disparity below ``min_disparity``."""
    d = np.asarray(disparity, dtype=np.float32)
    valid = d > 0
    if model == "none":
        return d
    if model == "pixel":
        noise = rng.normal(0.0, sigma_px, d.shape).astype(np.float32)
    elif model == "object":
        offsets = rng.normal(0.0, sigma_px, int(instance.max()) + 1).astype(np.float32)
        offsets[0] = 0.0
        noise = offsets[instance]
    else:
        raise ValueError(f"disparity noise must be one of {NOISE_MODELS}, got {model!r}")
    return np.where(valid, np.maximum(d + noise, 0.0), 0.0).astype(np.float32)


def drop_unconfident(disparity: np.ndarray, confidence: np.ndarray, foreground: np.ndarray,
                     min_confidence: float) -> np.ndarray:  # fmt: skip
    """(H, W) float32 px: ``disparity`` with the ``foreground`` (H, W bool) pixels whose ``confidence``
    (H, W, in [0, 1]) is below ``min_confidence`` set to 0 (invalid: no point); other pixels untouched."""
    d = np.asarray(disparity, dtype=np.float32)
    return np.where(foreground & (np.asarray(confidence) < min_confidence), np.float32(0.0), d).astype(np.float32)


def robust_plane(u: np.ndarray, v: np.ndarray, d: np.ndarray, weight: np.ndarray, iterations: int = 5) -> np.ndarray:
    """(3,) float64 (a, b, c) of the plane d = a u + b v + c through the (N,) pixel columns ``u``, rows
    ``v`` and disparities ``d`` (px), by iteratively reweighted least squares: prior weights ``weight``
    (N,) >= 0 times Tukey's biweight of the residuals (cut at ``TUKEY_C`` robust scales, the scale 1.4826
    x their median absolute value, at least ``MIN_SCALE_PX``). Too few weighted pixels for a plane: the
    weighted median as a constant (a = b = 0)."""
    u0, v0 = float(u.mean()), float(v.mean())
    su, sv = max(float(np.ptp(u)), 1.0), max(float(np.ptp(v)), 1.0)
    A = np.stack([(u - u0) / su, (v - v0) / sv, np.ones_like(u, dtype=np.float64)], axis=1)
    prior = np.asarray(weight, np.float64)
    w = prior.copy()
    coef = None
    for _ in range(iterations + 1):
        if int((w > 0).sum()) < 3:
            break
        sw = np.sqrt(w)
        sol, *_ = np.linalg.lstsq(A * sw[:, None], d * sw, rcond=None)
        coef = sol
        r = d - A @ sol
        scale = max(1.4826 * float(np.median(np.abs(r[w > 0]))), MIN_SCALE_PX)
        t = r / (TUKEY_C * scale)
        w = prior * np.where(np.abs(t) < 1.0, (1.0 - t * t) ** 2, 0.0)
    if coef is None:
        order = np.argsort(d)
        cum = np.cumsum(prior[order])
        c = float(d[order][np.searchsorted(cum, 0.5 * cum[-1])]) if cum[-1] > 0 else float(np.median(d))
        return np.array([0.0, 0.0, c])
    a, b = coef[0] / su, coef[1] / sv
    return np.array([a, b, coef[2] - a * u0 - b * v0])


def fit_instance_planes(disparity: np.ndarray, confidence: np.ndarray, instance: np.ndarray, fg_lookup: np.ndarray,
                        min_disparity: float, min_pixels: int) -> np.ndarray:  # fmt: skip
    """(H, W) float32 px: ``disparity`` with each foreground instance's valid pixels (instance id k of the
    (H, W) ``instance`` map with ``fg_lookup[k]``, disparity >= ``min_disparity``) replaced by the instance's
    :func:`robust_plane` (prior weights: the (H, W) ``confidence``), clipped at 0. Instances with fewer than
    ``min_pixels`` valid pixels, background and other classes' pixels keep their disparity."""
    d = np.asarray(disparity, dtype=np.float32).copy()
    conf = np.asarray(confidence, dtype=np.float64)
    inst = np.asarray(instance)
    valid = (d >= min_disparity) & np.asarray(fg_lookup, dtype=bool)[inst]
    rows, cols = np.nonzero(valid)
    ids = inst[rows, cols]
    order = np.argsort(ids, kind="stable")
    rows, cols, ids = rows[order], cols[order], ids[order]
    bounds = np.r_[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]]) if len(ids) else [], len(ids)].astype(np.int64)
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        if hi - lo < min_pixels:
            continue
        r, c = rows[lo:hi], cols[lo:hi]
        u, v = c.astype(np.float64), r.astype(np.float64)
        a, b, k = robust_plane(u, v, d[r, c].astype(np.float64), np.clip(conf[r, c], 1e-3, None))
        d[r, c] = np.maximum(a * u + b * v + k, 0.0).astype(np.float32)
    return d


def refine_disparity(disparity: np.ndarray, confidence: np.ndarray, instance: np.ndarray, fg_lookup: np.ndarray,
                     params: CloudsConfig) -> np.ndarray:  # fmt: skip
    """(H, W) float32 px: the refinement options of ``params`` applied in order -- :func:`drop_unconfident`
    (``min_confidence`` > 0), then :func:`fit_instance_planes` (``instance_fit="plane"``) on what is left."""
    d = np.asarray(disparity, dtype=np.float32)
    if params.min_confidence > 0:
        d = drop_unconfident(d, confidence, np.asarray(fg_lookup, dtype=bool)[instance], params.min_confidence)
    if params.instance_fit == "plane":
        d = fit_instance_planes(
            d, confidence, instance, fg_lookup, params.min_disparity, params.instance_fit_min_pixels
        )
    return d


@dataclass(frozen=True)
class _Job:
    frames: str
    masks: str
    disparity: str | None
    classes: tuple[str, ...]
    params: CloudsConfig  # its source, lidar channel and disparity noise too
    seed: int
    measure_splits: tuple[str, ...]
    height_scale: float


def _check_ids(reader: SplitReader, expected: list[str], what: str) -> None:
    if reader.frame_ids != expected:
        missing = [f for f in expected if f not in set(reader.frame_ids)]
        detail = f"frame {missing[0]} is missing" if missing else "frames are in another order"
        raise StoreError(f"{reader.path}: {what} split {reader.split!r} does not match the frames store: {detail}")


def _frame(job: _Job, split: str, index: int) -> dict[str, Any]:
    fr = StoreReader(job.frames, FRAMES).split(split)
    mstore = StoreReader(job.masks, MASKS)
    ms = mstore.split(split)
    frame_id = fr.frame_ids[index]
    calib = Calibration.from_array(fr.frame("calib", index))
    instance = ms.map("instance", index)
    types = ms.ragged("instances", index, "type")
    lookup = instance_lookup(types, list(mstore.attrs["classes"]), foreground_classes(job.classes))  # type: ignore[arg-type]
    road = ms.map("road", index) if ms.has("road") else None
    seed = job.seed * 1_000_003 + index
    no_disparity = False
    if job.params.source in DISPARITY_SOURCES:
        assert job.disparity is not None
        if job.params.source == "depth":  # the completed GT depth as disparity (noise of a known size), confidence 1
            disparity = StoreReader(job.disparity, DEPTH_GT).split(split).map("disparity", index)
            if job.params.depth_noise != "none":
                rng = np.random.default_rng([job.seed, NOISE_STREAM, index])
                disparity = add_disparity_noise(disparity, instance, job.params.depth_noise, job.params.depth_noise_px, rng)
            confidence = np.ones_like(disparity)
        else:
            ds = StoreReader(job.disparity, DISPARITY).split(split)
            disparity, confidence = ds.map("disparity", index), ds.map("confidence", index)
        if disparity.shape != instance.shape:
            raise StoreError(f"{job.disparity}: frame {frame_id} ({split}) disparity is {disparity.shape} but its "
                             f"masks in {job.masks} are {instance.shape}")  # fmt: skip
        if job.params.refines():
            disparity = refine_disparity(disparity, confidence, instance, lookup, job.params)
        no_disparity = not bool((disparity >= job.params.min_disparity).any())
        cloud = stereo_cloud(disparity, confidence, instance, lookup, road, calib.P2,
                             stereo_baseline(calib), job.params, seed)  # fmt: skip
    else:
        cloud = lidar_cloud(fr.ragged("lidar", index), lookup[instance], region_mask(instance, road, calib.P2, job.params),
                            calib.P2, job.params, job.params.lidar_channel, seed)  # fmt: skip
    result: dict[str, Any] = {
        "points": {"values": cloud.values, "kind": cloud.kind}, "plane": cloud.plane,
        "plane_fallback": np.bool_(cloud.fallback), "counts": cloud.counts(),
        "_info": {"no_disparity": no_disparity, "fit_points": cloud.fit_points, "inliers": cloud.inliers},
    }  # fmt: skip
    if split in job.measure_splits and fr.has("labels"):
        labels = columns_to_labels(fr.ragged("labels", index, "values"), fr.ragged("labels", index, "type"))
        gt_plane = fr.frame("plane", index) if fr.has("plane") else None
        result["_measure"] = frame_measurements(cloud.values, cloud.kind, cloud.plane, cloud.fallback, labels,
                                                list(job.classes), gt_plane, job.height_scale,
                                                fg_classes=foreground_classes(job.classes))  # fmt: skip
    return result


def _frame_at(job: _Job, offsets: dict[str, int], split: str, index: int) -> dict[str, Any]:
    """:func:`_frame` of frame ``offsets[split] + index``: the ``index``-th frame of a shard."""
    return _frame(job, split, offsets[split] + index)


def build_clouds(frames: str | Path, masks: str | Path, out: str | Path, classes: list[str], params: CloudsConfig,
                 disparity: str | Path | None = None, splits: list[str] | None = None, measure_splits: tuple[str, ...] = ("val",), seed: int = 0,
                 height_scale: float = 1.0, workers: int = 1, shard_bytes: int = DEFAULT_SHARD_BYTES,
                 attrs: dict[str, Any] | None = None, progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Write the clouds of ``classes`` for ``splits`` (default: every split of the frames store that the
    masks (and disparity) stores hold) to ``out``; returns per-split statistics and, for
    ``measure_splits``, the measurements of :func:`pipeline.clouds.metrics.summarize`.

    ``disparity``: the store the points come from, by ``params.source``: the network's disparity store
    (``stereo``), SGBM's (``sgbm``, :mod:`pipeline.eval.sgbm_store`) or the ``depth_gt`` store (``depth``);
    ``lidar`` reads the frames store's scans and needs none.
    """
    stats = build_cloud_records(frames, masks, out, classes, params, disparity=disparity, splits=splits, measure_splits=measure_splits, seed=seed,
                                height_scale=height_scale, workers=workers, shard_bytes=shard_bytes, attrs=attrs,
                                progress=progress)  # fmt: skip
    return summarize_records(stats)


def build_cloud_records(frames: str | Path, masks: str | Path, out: str | Path, classes: list[str],
                        params: CloudsConfig, disparity: str | Path | None = None, splits: list[str] | None = None,
                        measure_splits: tuple[str, ...] = ("val",), seed: int = 0, height_scale: float = 1.0,
                        workers: int = 1, shard_bytes: int = DEFAULT_SHARD_BYTES, attrs: dict[str, Any] | None = None,
                        progress: bool = True, frame_ranges: dict[str, range] | None = None
                        ) -> dict[str, dict[str, Any]]:  # fmt: skip
    """:func:`build_clouds` without the summary: returns, per split, the per-frame records
    (JSON-serialisable) that :func:`summarize_records` turns into the statistics, so the records of
    several shards, concatenated in order, summarise to the numbers of one run over every frame.

    ``frame_ranges``: per split, the frame indices to write (one shard, :mod:`pipeline.shards`);
    seeds use a frame's index in its split, so a shard's clouds are those of a run over every frame.
    """
    source, lidar_channel = params.source, params.lidar_channel
    if source in DISPARITY_SOURCES and disparity is None:
        raise ValueError(f"a cloud of source {source!r} needs its disparity store (source=depth: the depth_gt store)")
    fstore = StoreReader(frames, FRAMES)
    mstore = StoreReader(masks, MASKS)
    dstore = (
        StoreReader(disparity, source_schema(source)) if disparity is not None and source in DISPARITY_SOURCES else None
    )
    have = [s for s in fstore.splits if s in mstore.splits and (dstore is None or s in dstore.splits)]
    chosen = splits or have
    ids = {}
    offsets = {}
    for s in chosen:
        if s not in have:
            raise StoreError(f"split {s!r} is not in every input store ({frames}, {masks}, {disparity})")
        _check_ids(mstore.split(s), fstore.split_ids[s], "masks")
        if dstore is not None:
            _check_ids(dstore.split(s), fstore.split_ids[s], "disparity")
        r = frame_ranges[s] if frame_ranges is not None else range(len(fstore.split_ids[s]))
        ids[s] = fstore.split_ids[s][r.start : r.stop]
        offsets[s] = r.start
    job = _Job(str(frames), str(masks), str(disparity) if dstore is not None else None, tuple(classes), params,
               seed, tuple(measure_splits), height_scale)  # fmt: skip
    stats: dict[str, dict[str, Any]] = {s: {"frames": len(v), "points": [], "fallback": 0, "empty_frames": 0,
                                            "no_disparity_frames": 0, "measure": []} for s, v in ids.items()}  # fmt: skip

    def on_result(split: str, _i: int, r: dict[str, Any]) -> None:
        st = stats[split]
        st["points"].append([int(c) for c in r["counts"]])
        st["fallback"] += int(r["plane_fallback"])
        st["empty_frames"] += int(r["counts"][2] == 0)
        st["no_disparity_frames"] += int(r["_info"]["no_disparity"])
        if "_measure" in r:
            st["measure"].append({k: v.item() if isinstance(v, np.generic) else v for k, v in r["_measure"].items()})

    map_frames(partial(_frame_at, job, offsets), out, CLOUDS, "clouds", ids, workers=workers, shard_bytes=shard_bytes,
               attrs={"classes": list(classes), "foreground_classes": foreground_classes(classes), "source": source,
                      "masks": str(masks),
                      "lidar_channel": lidar_channel if source == "lidar" else None,
                      **({"depth_noise": {"model": params.depth_noise, "sigma_px": params.depth_noise_px}}
                         if params.depth_noise != "none" else {}),
                      **({"refinement": params.refinement()} if params.refines() else {}),
                      "params": params.construction(),
                      **(attrs or {})},
               progress=progress, on_result=on_result)  # fmt: skip
    return stats


def merge_records(parts: list[dict[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """The records of several shards (each as :func:`build_cloud_records` returns), concatenated in order."""
    out: dict[str, dict[str, Any]] = {}
    for part in parts:
        for s, st in part.items():
            acc = out.setdefault(s, {"frames": 0, "points": [], "fallback": 0, "empty_frames": 0,
                                     "no_disparity_frames": 0, "measure": []})  # fmt: skip
            for key in ("frames", "fallback", "empty_frames", "no_disparity_frames"):
                acc[key] += int(st[key])
            acc["points"].extend(st["points"])
            acc["measure"].extend(st["measure"])
    return out


def summarize_records(stats: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per split: frame and point statistics and, where measured, :func:`pipeline.clouds.metrics.summarize`."""
    from pipeline.clouds.metrics import summarize

    summary: dict[str, Any] = {}
    for s, st in stats.items():
        counts = np.array(st["points"], np.int64).reshape(-1, 3)
        summary[s] = {
            "frames": st["frames"], "plane_fallback_frames": st["fallback"], "empty_frames": st["empty_frames"],
            "no_disparity_frames": st["no_disparity_frames"],
            "mean_points": {k: float(counts[:, i].mean()) if len(counts) else 0.0
                            for i, k in enumerate(("foreground", "ground", "total"))},
        }  # fmt: skip
        if st["measure"]:
            summary[s]["measurements"] = summarize(st["measure"])
    return summary
