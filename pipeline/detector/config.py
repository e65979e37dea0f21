"""Configuration of the PointRCNN detector: structure and sizes (the profile scales them), targets, NMS.

Defaults are the published PointRCNN (``tools/cfgs/default.yaml``) constants; ``width`` multiplies
every MLP width (1.0 = published). Lengths in metres, angles in radians.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

# Mean object sizes (h, w, l) in metres: PointRCNN's CLS_MEAN_SIZE for Car, OpenPCDet's for the others.
MEAN_SIZES: dict[str, tuple[float, float, float]] = {
    "Car": (1.5256, 1.6286, 3.8831),
    "Pedestrian": (1.73, 0.6, 0.8),
    "Cyclist": (1.73, 0.6, 1.76),
}
# Classes trained as another class (PointRCNN's INCLUDE_SIMILAR_TYPE, train split only).
SIMILAR_TYPE = {"Van": "Car", "Person_sitting": "Pedestrian"}


@dataclass(frozen=True)
class DetectorNetConfig:
    """Everything that fixes the network's shape and its decoding (saved with the model)."""

    classes: tuple[str, ...] = ("Car",)
    use_confidence: bool = True  # the cloud's 4th channel (confidence) as an input feature
    num_points: int = 16384
    width: float = 1.0
    sa_npoints: tuple[int, ...] = (4096, 1024, 256, 64)
    sa_radii: tuple[tuple[float, float], ...] = ((0.1, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0))
    sa_nsamples: tuple[int, int] = (16, 32)
    # RPN bin-based box coding
    loc_scope: float = 3.0
    loc_bin_size: float = 0.5
    num_head_bin: int = 12
    # RCNN
    roi_points: int = 512
    pool_extra_width: float = 1.0
    rcnn_npoints: tuple[int, int] = (128, 32)
    rcnn_radii: tuple[float, float] = (0.2, 0.4)
    rcnn_nsample: int = 64
    rcnn_loc_scope: float = 1.5
    rcnn_loc_bin_size: float = 0.5
    rcnn_num_head_bin: int = 9
    depth_normalizer: float = 70.0
    seg_threshold: float = 0.3  # RPN score above which a point is foreground (the RCNN's mask input)

    def __post_init__(self) -> None:
        for name in ("classes", "sa_npoints", "sa_nsamples", "rcnn_npoints", "rcnn_radii"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(self, "sa_radii", tuple(tuple(r) for r in self.sa_radii))
        unknown = [c for c in self.classes if c not in MEAN_SIZES]
        if not self.classes or unknown:
            raise ValueError(f"detector classes must be some of {sorted(MEAN_SIZES)}, got {list(self.classes)}")
        if len(self.sa_npoints) != 4 or len(self.sa_radii) != 4:
            raise ValueError("the backbone has 4 set-abstraction levels: give 4 npoints and 4 radius pairs")
        if self.sa_npoints[0] > self.num_points or list(self.sa_npoints) != sorted(self.sa_npoints, reverse=True):
            raise ValueError(f"sa_npoints {self.sa_npoints} must decrease from at most num_points {self.num_points}")
        if not self.width > 0:
            raise ValueError("width must be > 0")

    @property
    def in_channels(self) -> int:
        """Point feature channels besides xyz."""
        return 1 if self.use_confidence else 0

    @property
    def mean_sizes(self) -> list[tuple[float, float, float]]:
        return [MEAN_SIZES[c] for c in self.classes]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DetectorNetConfig:
        return cls(**d)


@dataclass(frozen=True)
class ProposalConfig:
    """RPN proposal selection: distance split at ``split_depth`` (70 % / 30 % of the budgets), BEV NMS."""

    pre_nms: int = 9000
    post_nms: int = 512
    nms_threshold: float = 0.85
    split_depth: float = 40.0
    max_depth: float = 80.0
    near_fraction: float = 0.7


@dataclass(frozen=True)
class TargetConfig:
    """RPN ignore band and RCNN RoI sampling (published values)."""

    gt_extra_width: float = 0.2
    rois_per_frame: int = 64
    fg_ratio: float = 0.5
    reg_fg_thresh: float = 0.55
    cls_fg_thresh: float = 0.6
    cls_bg_thresh: float = 0.45
    cls_bg_thresh_lo: float = 0.05
    hard_bg_ratio: float = 0.8
    roi_jitter: bool = True


@dataclass(frozen=True)
class AugmentConfig:
    """Stage-1 augmentation (published): global rotation, scale, flip, GT sampling."""

    rotation: float = 0.17453292519943295  # pi / 18
    scale: tuple[float, float] = (0.95, 1.05)
    flip: bool = True
    gt_sampling: bool = True
    gt_sample_range: tuple[int, int] = (10, 15)  # extra objects per frame: randint(lo, hi), hi excluded
    gt_sample_min_points: int = 5
    gt_sample_tries: int = 100
    hard_fraction: float = 0.6
    hard_max_points: int = 100

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", tuple(self.scale))
        object.__setattr__(self, "gt_sample_range", tuple(self.gt_sample_range))


@dataclass(frozen=True)
class DetectConfig:
    """Test-time settings: proposals, final score threshold and rotated BEV NMS."""

    proposals: ProposalConfig = field(default_factory=lambda: ProposalConfig(post_nms=100, nms_threshold=0.8))
    score_threshold: float = 0.3
    final_nms: float = 0.1
