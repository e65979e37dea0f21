"""Configuration of the PointRCNN detector: the params schema of sections ``detector`` and ``profile.detector``.

Every knob is declared once, here, without a default: its value comes from ``conf/`` (``conf/detector/``
for the structure and method constants, PointRCNN's published ``tools/cfgs/default.yaml``; ``conf/profile/``
for the sizes and schedules). The section dataclasses (:class:`DetectorConfig`, :class:`DetectorTrainConfig`)
are loaded from params by the stages; the objects the library works with are built from them here:

- :class:`DetectorNetConfig` (network shape and decoding, saved with the model) = the classes of the
  group + :class:`NetStructure` (in ``detector``) + :class:`NetSizes` (in ``profile.detector``);
- :class:`TargetConfig` = ``detector.targets`` + ``profile.detector.rois_per_frame``;
- :class:`AugmentConfig` = ``detector.augment`` + ``profile.detector.gt_sample_range``;
- :class:`ProposalConfig` is ``detector.train_proposals`` / ``.test_proposals`` itself;
- :class:`DetectConfig` = ``detector.test_proposals``, ``score_threshold``, ``final_nms``.

A new knob is a field of one of these dataclasses and a line in its conf group. ``width`` multiplies
every MLP width (1.0 = published). Lengths in metres, angles in radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

# Mean object sizes (h, w, l) in metres: PointRCNN's CLS_MEAN_SIZE for Car, OpenPCDet's for the others.
MEAN_SIZES: dict[str, tuple[float, float, float]] = {
    "Car": (1.5256, 1.6286, 3.8831),
    "Pedestrian": (1.73, 0.6, 0.8),
    "Cyclist": (1.73, 0.6, 1.76),
}


def _part(obj: Any, part: type) -> dict[str, Any]:
    """The values of ``obj`` for the fields of dataclass ``part`` (one of ``obj``'s bases)."""
    return {f.name: getattr(obj, f.name) for f in fields(part)}


def _tuples(obj: Any, names: Sequence[str]) -> None:
    """Lists from params become tuples (frozen, hashable, and as saved with a model)."""
    for name in names:
        value = getattr(obj, name)
        object.__setattr__(obj, name, tuple(tuple(v) if isinstance(v, (list, tuple)) else v for v in value))


# ---------------------------------------------------------------------------------------------------
# Section parts
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NetStructure:
    """The network's structure and decoding constants (in section ``detector``)."""

    use_confidence: bool  # the cloud's 4th channel (confidence) as an input feature
    sa_radii: list[list[float]]  # m, the 4 MSG levels' radius pairs (held as a tuple of pairs)
    loc_scope: float  # RPN bin-based box coding
    loc_bin_size: float
    num_head_bin: int
    pool_extra_width: float  # m; RoI point pooling grows each RoI by this
    rcnn_radii: tuple[float, float]
    rcnn_loc_scope: float
    rcnn_loc_bin_size: float
    rcnn_num_head_bin: int
    depth_normalizer: float
    seg_threshold: float  # RPN score above which a point is foreground (the RCNN's mask input)

    def __post_init__(self) -> None:
        _tuples(self, ("sa_radii", "rcnn_radii"))


@dataclass(frozen=True)
class NetSizes:
    """The network's sizes (in section ``profile.detector``)."""

    num_points: int
    width: float
    sa_npoints: tuple[int, ...]
    sa_nsamples: tuple[int, int]
    roi_points: int
    rcnn_npoints: tuple[int, int]
    rcnn_nsample: int

    def __post_init__(self) -> None:
        _tuples(self, ("sa_npoints", "sa_nsamples", "rcnn_npoints"))


@dataclass(frozen=True)
class TargetParams:
    """RPN ignore band and RCNN RoI sampling (``detector.targets``)."""

    gt_extra_width: float
    fg_ratio: float
    reg_fg_thresh: float
    cls_fg_thresh: float
    cls_bg_thresh: float
    cls_bg_thresh_lo: float
    hard_bg_ratio: float
    roi_jitter: bool


@dataclass(frozen=True)
class AugmentParams:
    """Stage-1 augmentation (``detector.augment``): global rotation, scale, flip, GT sampling."""

    rotation: float
    scale: tuple[float, float]
    flip: bool
    gt_sampling: bool
    gt_sample_min_points: int
    gt_sample_tries: int
    hard_fraction: float
    hard_max_points: int

    def __post_init__(self) -> None:
        _tuples(self, ("scale",))


@dataclass(frozen=True)
class ProposalConfig:
    """RPN proposal selection (``detector.train_proposals`` / ``.test_proposals``): distance split at
    ``split_depth`` (``near_fraction`` / the rest of the budgets), BEV NMS."""

    pre_nms: int
    post_nms: int
    nms_threshold: float
    split_depth: float
    max_depth: float
    near_fraction: float


@dataclass(frozen=True)
class OptimConfig:
    """Adam with true weight decay on the one-cycle schedule (``detector.optim``)."""

    div_factor: float
    pct_start: float
    moms: tuple[float, float]
    weight_decay: float
    grad_clip: float | None

    def __post_init__(self) -> None:
        _tuples(self, ("moms",))


@dataclass  # not frozen: nested in a section OmegaConf creates while merging (profile.detector)
class PhaseConfig:
    """One training phase (``profile.detector.rpn`` / ``.rcnn``): one-cycle Adam."""

    epochs: int
    batch_size: int
    lr: float  # the one-cycle maximum


# ---------------------------------------------------------------------------------------------------
# The two params sections
# ---------------------------------------------------------------------------------------------------


SAMPLING_RULES = ("pointrcnn", "half_far")


@dataclass(frozen=True)
class PointSampling:
    """How a cloud is sampled to the network's fixed point count (``detector.sampling`` and
    ``detector.far_depth``). ``pointrcnn``: every point at least ``far_depth`` m deep is kept and the
    rest filled with nearer ones (PointRCNN's rule for LiDAR, at 40 m). ``half_far``: half of the points
    from at least ``far_depth`` m deep and half from nearer, the side with too few points filled from the
    other (the paper's rule for stereo clouds, Sec. IV: "half of the points that have depth larger than
    20 m").

    ``foreground_share`` (``detector.foreground_share``, beyond the paper; 0: off): the share of the
    points taken from the cloud's foreground (its points of kind 0, inside the test-time masks; the rest
    are ground-plane points), the rule applied among them and the ground drawn at random; the side with
    too few points filled from the other. Off, every point is drawn alike, as the rule says."""

    rule: str
    far_depth: float  # m, rect-frame depth z
    foreground_share: float = 0.0  # of the sampled points, at most; 0: the kinds are not looked at

    def __post_init__(self) -> None:
        if self.rule not in SAMPLING_RULES:
            raise ValueError(f"detector sampling must be one of {SAMPLING_RULES}, got {self.rule!r}")
        if not self.far_depth > 0:
            raise ValueError(f"detector far_depth must be > 0 m, got {self.far_depth}")
        if not 0.0 <= self.foreground_share <= 1.0:
            raise ValueError(f"detector foreground_share must be in [0, 1], got {self.foreground_share}")


@dataclass(frozen=True)
class DetectorConfig(NetStructure):
    """Section ``detector``: the structure (:class:`NetStructure`) and the method constants."""

    name: str
    sampling: str  # input sampling rule: pointrcnn (keep every point beyond far_depth) | half_far (the paper's)
    far_depth: float  # m; the depth that splits near from far points for the sampling rule
    foreground_share: float  # of the sampled points from the foreground (kind 0); 0: every point alike
    focal_alpha: float
    focal_gamma: float
    targets: TargetParams
    augment: AugmentParams
    train_proposals: ProposalConfig
    test_proposals: ProposalConfig
    score_threshold: float
    final_nms: float
    optim: OptimConfig

    def point_sampling(self) -> PointSampling:
        """How a cloud is sampled to ``num_points`` (training and detection alike)."""
        return PointSampling(self.sampling, self.far_depth, self.foreground_share)

    def detect_config(self) -> DetectConfig:
        """The test-time settings."""
        return DetectConfig(self.test_proposals, self.score_threshold, self.final_nms)


@dataclass(frozen=True)
class DetectorTrainConfig(NetSizes):
    """Section ``profile.detector``: the sizes (:class:`NetSizes`) and the training schedule."""

    rois_per_frame: int
    gt_sample_range: tuple[int, int]  # extra GT objects per frame: randint(lo, hi), hi excluded
    rpn: PhaseConfig
    rcnn: PhaseConfig
    checkpoint_every: int
    log_every: int
    num_workers: int
    nproc: int
    device: str
    threads: int  # torch intra-op threads of the detector stages (0: torch's default)
    cache_mb: int  # train frames kept in memory per process, MiB (0: read from the stores every epoch)

    def __post_init__(self) -> None:
        NetSizes.__post_init__(self)
        _tuples(self, ("gt_sample_range",))
        if self.cache_mb < 0:
            raise ValueError(f"profile.detector.cache_mb must be >= 0, got {self.cache_mb}")


# ---------------------------------------------------------------------------------------------------
# What the library works with
# ---------------------------------------------------------------------------------------------------

# The order of the network config in a model file, kept so the model files of the same params stay byte
# for byte those of earlier versions; a field added later follows these in declaration order.
_SAVED_ORDER = ("classes", "use_confidence", "num_points", "width", "sa_npoints", "sa_radii", "sa_nsamples",
                "loc_scope", "loc_bin_size", "num_head_bin", "roi_points", "pool_extra_width", "rcnn_npoints",
                "rcnn_radii", "rcnn_nsample", "rcnn_loc_scope", "rcnn_loc_bin_size", "rcnn_num_head_bin",
                "depth_normalizer", "seg_threshold")  # fmt: skip


@dataclass(frozen=True)
class DetectorNetConfig(NetSizes, NetStructure):
    """Everything that fixes the network's shape and its decoding (saved with the model)."""

    classes: tuple[str, ...]

    def __post_init__(self) -> None:
        NetStructure.__post_init__(self)
        NetSizes.__post_init__(self)
        _tuples(self, ("classes",))
        unknown = [c for c in self.classes if c not in MEAN_SIZES]
        if not self.classes or unknown:
            raise ValueError(f"detector classes must be some of {sorted(MEAN_SIZES)}, got {list(self.classes)}")
        if len(self.sa_npoints) != 4 or len(self.sa_radii) != 4:
            raise ValueError("the backbone has 4 set-abstraction levels: give 4 npoints and 4 radius pairs")
        if self.sa_npoints[0] > self.num_points or list(self.sa_npoints) != sorted(self.sa_npoints, reverse=True):
            raise ValueError(f"sa_npoints {self.sa_npoints} must decrease from at most num_points {self.num_points}")
        if not self.width > 0:
            raise ValueError("width must be > 0")

    @classmethod
    def build(cls, classes: Sequence[str], det: DetectorConfig, train: DetectorTrainConfig) -> DetectorNetConfig:
        """The network of class group ``classes`` from the ``detector`` and ``profile.detector`` sections."""
        return cls(classes=tuple(classes), **_part(det, NetStructure), **_part(train, NetSizes))

    @property
    def in_channels(self) -> int:
        """Point feature channels besides xyz."""
        return 1 if self.use_confidence else 0

    @property
    def mean_sizes(self) -> list[tuple[float, float, float]]:
        return [MEAN_SIZES[c] for c in self.classes]

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {**{k: d[k] for k in _SAVED_ORDER}, **{k: v for k, v in d.items() if k not in _SAVED_ORDER}}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DetectorNetConfig:
        return cls(**d)


@dataclass(frozen=True)
class TargetConfig(TargetParams):
    """RPN ignore band and RCNN RoI sampling, with the RoIs sampled per frame."""

    rois_per_frame: int

    @classmethod
    def build(cls, det: DetectorConfig, train: DetectorTrainConfig) -> TargetConfig:
        return cls(**_part(det.targets, TargetParams), rois_per_frame=train.rois_per_frame)


@dataclass(frozen=True)
class AugmentConfig(AugmentParams):
    """Stage-1 augmentation, with the number of GT objects pasted per frame."""

    gt_sample_range: tuple[int, int]  # extra objects per frame: randint(lo, hi), hi excluded

    def __post_init__(self) -> None:
        AugmentParams.__post_init__(self)
        _tuples(self, ("gt_sample_range",))

    @classmethod
    def build(cls, det: DetectorConfig, train: DetectorTrainConfig) -> AugmentConfig:
        return cls(**_part(det.augment, AugmentParams), gt_sample_range=train.gt_sample_range)


@dataclass(frozen=True)
class DetectConfig:
    """Test-time settings: proposals, final score threshold and rotated BEV NMS."""

    proposals: ProposalConfig
    score_threshold: float
    final_nms: float
