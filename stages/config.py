"""Typed views of ``params.yaml``: one dataclass per params section, checked at load.

``params.yaml`` is the Hydra composition of ``conf/`` (``dvc exp run`` writes it). A stage loads the
sections it reads with :func:`load_section`; an unknown key or a value of the wrong type is an error
that names the key, before any work is done. Library dataclasses (e.g. ``SynthConfig``) are used as
section schemas where a section maps one-to-one onto a library object, so every knob is declared once.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from pipeline.synth.config import SynthConfig

T = TypeVar("T")

PARAMS_FILE_ENV = "CGSTEREO_PARAMS"


class ParamsError(ValueError):
    """params.yaml is missing, lacks a section, or a section does not match its schema."""


@dataclass(frozen=True)
class PathsConfig:
    synthetic_root: str
    frames: str
    depth_gt: str
    masks_gt: str
    disparity_dir: str
    models_dir: str
    logs_dir: str
    metrics_dir: str
    plots_dir: str
    stereo_models: str
    checkpoints_dir: str
    seg_model: str = "data/models/seg.pt"
    clouds_dir: str = "data/derived/clouds"
    export_dir: str = "data/derived/kitti_export"
    detector_models: str = "data/models/detector"
    detections_dir: str = "data/derived/detections"
    detection_results: str = "data/derived/kitti_results"


@dataclass(frozen=True)
class DataConfig:
    name: str
    root: str
    splits: list[str]
    synth: SynthConfig = field(default_factory=SynthConfig)


@dataclass(frozen=True)
class StereoTrainConfig:
    """Network size and training schedule of the stereo models (``profile.stereo``)."""

    width: float
    tree_levels: list[int]
    decoder_channels: int
    epochs: int
    batch_size: int
    lr: float
    milestones: list[int]
    gamma: float
    crop: list[int]
    swap_flip: bool
    grad_clip: float | None
    ema_decay: float | None
    checkpoint_every: int
    log_every: int
    num_workers: int
    val_frames: int
    nproc: int
    device: str
    warmup_steps: int = 0  # linear LR warm-up (steps); with lr_schedule "cosine" a per-step schedule
    lr_schedule: str = "step"  # "step": x gamma at epoch milestones | "cosine": to 0 over the run
    level_diagnostic_frames: int = 4  # val frames of the per-level EPE diagnostic (0: off)
    levels: int | None = None  # pyramid levels decoded from first_level on (None: down to the finest)
    first_level: int = 0  # coarse pyramid levels not decoded (0: from stride 64, as published; 1: from 32)
    shared_epochs: int = 0  # of epochs: first trained with one decoder, which then starts both split
    # decoders (the paper starts both from one pretrained HD3); 0: split from the start


@dataclass(frozen=True)
class SegTrainConfig:
    """Network size and training schedule of the segmentation network (``profile.seg``)."""

    width: float
    levels: int
    input_scale: float
    epochs: int
    batch_size: int
    lr: float
    milestones: list[int]
    gamma: float
    crop: list[int]
    fg_weight: float
    class_balance: float
    class_weight_cap: float
    checkpoint_every: int
    log_every: int
    num_workers: int
    val_frames: int
    device: str


@dataclass(frozen=True)
class ProfileConfig:
    name: str
    workers: int
    shard_mb: int
    stereo_groups: list[str]
    stereo: StereoTrainConfig
    seg: SegTrainConfig | None = None
    detector: DetectorTrainConfig | None = None


@dataclass(frozen=True)
class StereoModelConfig:
    split: bool
    confidence: str
    corr_range: list[int]
    fuse_embeddings: bool


@dataclass(frozen=True)
class StereoLossConfig:
    lambda_fg: float | None
    alpha: float
    level_weights: list[float]
    pc_beta: float
    decomposition: str
    fg_depth_weight: float = 0.0  # L_fg weights its pixels by depth ** p (pipeline.stereo.losses.depth_weights)


@dataclass(frozen=True)
class StereoConfig:
    name: str
    model: StereoModelConfig
    loss: StereoLossConfig
    init_checkpoint: str | None
    sync_split_decoders: bool = False  # start both split decoder chains from the same weights (paper)


@dataclass(frozen=True)
class SgbmParams:
    """OpenCV StereoSGBM settings of the classical baseline (``stereo_eval.sgbm``), chosen on train."""

    num_disparities: int = 64
    block_size: int = 5
    p1_scale: int = 8  # P1 = p1_scale * channels * block_size ** 2
    p2_scale: int = 32
    uniqueness_ratio: int = 10
    disp12_max_diff: int = 1
    speckle_window_size: int = 100
    speckle_range: int = 2
    mode: str = "sgbm"  # sgbm | hh | sgbm_3way


@dataclass(frozen=True)
class StereoEvalConfig:
    gt: str
    far_depth: float
    confidence_bin: float
    d1_abs_px: float = 3.0  # KITTI 2015 D1: outlier when the error exceeds both thresholds
    d1_rel: float = 0.05
    distance_bands: list[float] = field(default_factory=lambda: [20.0, 40.0])  # m, confidence per band
    sgbm: SgbmParams = field(default_factory=SgbmParams)


@dataclass(frozen=True)
class MasksConfig:
    name: str
    store: str
    run_segment: list[str] = field(default_factory=list)  # [learned]: stage segment@learned runs
    run_external: list[str] = field(default_factory=list)  # [external]: stage masks_external@external runs
    external_dir: str | None = None  # masks=external: folder of <frame id>.png Cityscapes train-id maps
    rider_dilation: int = 5  # px
    min_area: int = 10  # px
    class_map: dict[str, str] = field(default_factory=dict)

    @property
    def oracle(self) -> bool:
        """True for ``masks=labels``: test-time masks projected from the GT labels."""
        return self.name == "labels"


@dataclass(frozen=True)
class SegmentConfig:
    min_area: int


@dataclass(frozen=True)
class CloudsConfig:
    """``clouds`` (conf/clouds/): see pipeline/clouds/build.py for every knob."""

    source: str
    lidar_channel: str
    min_disparity: float
    max_depth: float
    x_range: list[float]
    y_range: list[float]
    z_range: list[float]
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


@dataclass(frozen=True)
class ExportCloudsConfig:
    files: str


@dataclass(frozen=True)
class MaskGtConfig:
    lift: float


def read_seed(params: dict[str, Any]) -> int:
    """The global ``seed`` (a non-negative integer)."""
    seed = params.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ParamsError(f"params key 'seed' must be a non-negative integer, got {seed!r}")
    return seed


def read_class_group(params: dict[str, Any], group: str) -> list[str]:
    """The class names of ``class_groups.<group>`` (a non-empty list of strings)."""
    groups = params.get("class_groups")
    if not isinstance(groups, dict):
        raise ParamsError("params.yaml has no section 'class_groups'")
    if group not in groups:
        raise ParamsError(f"class group {group!r} is not in params class_groups {sorted(groups)}")
    classes = groups[group]
    if not isinstance(classes, list) or not classes or not all(isinstance(c, str) for c in classes):
        raise ParamsError(f"params key 'class_groups.{group}' must be a non-empty list of class names")
    return list(classes)


def params_path(explicit: str | Path | None = None) -> Path:
    """The params file: ``explicit``, else ``$CGSTEREO_PARAMS``, else ``params.yaml`` in the working dir."""
    return Path(explicit or os.environ.get(PARAMS_FILE_ENV) or "params.yaml")


def read_params(path: str | Path | None = None) -> dict[str, Any]:
    """Read the whole params file as a plain dict."""
    p = params_path(path)
    if not p.is_file():
        raise ParamsError(f"{p}: params file not found (run from the project root, or `dvc exp run`)")
    data = yaml.safe_load(p.read_text())
    if not isinstance(data, dict):
        raise ParamsError(f"{p}: expected a mapping at the top level")
    return data


def load_section(params: dict[str, Any], key: str, schema: type[T]) -> T:
    """Load ``params[key]`` (a dotted key, e.g. ``"data"`` or ``"stereo.loss"``) into dataclass ``schema``.

    Raises :class:`ParamsError` naming the key on a missing section, an unknown key, a missing
    required value, or a value of the wrong type.
    """
    node: Any = params
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ParamsError(f"params.yaml has no section {key!r}")
        node = node[part]
    try:
        base = OmegaConf.structured(schema)
        _writable(base)  # frozen dataclasses give read-only nodes; the merge must write into them
        merged = OmegaConf.merge(base, node)
        obj = OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        where = f"{key}.{exc.full_key}" if getattr(exc, "full_key", None) else key
        msg = getattr(exc, "msg", None) or str(exc)
        raise ParamsError(f"params key '{where}' does not match {schema.__name__}: {msg}") from None
    assert isinstance(obj, schema)
    return obj


def _writable(node: Any) -> None:
    OmegaConf.set_readonly(node, False)
    if isinstance(node, DictConfig):
        for key in node:
            child = node._get_node(key)
            if isinstance(child, (DictConfig, ListConfig)):
                _writable(child)


def stage_parser(description: str) -> argparse.ArgumentParser:
    """The command line every stage accepts: ``--params`` (default params.yaml)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--params", default=None, help="params file (default: $CGSTEREO_PARAMS or params.yaml)")
    return parser


@dataclass  # not frozen: an optional section of ProfileConfig (OmegaConf merges into it)
class DetectorPhaseConfig:
    """One training phase of the detector (``profile.detector.rpn`` / ``.rcnn``): one-cycle Adam."""

    epochs: int
    batch_size: int
    lr: float  # the one-cycle maximum


@dataclass  # not frozen: an optional section of ProfileConfig (OmegaConf merges into it)
class DetectorTrainConfig:
    """Sizes and schedules of the PointRCNN detector (``profile.detector``); structure in ``detector``."""

    num_points: int
    width: float
    sa_npoints: list[int]
    sa_nsamples: list[int]
    roi_points: int
    rcnn_npoints: list[int]
    rcnn_nsample: int
    rois_per_frame: int
    gt_sample_range: list[int]
    rpn: DetectorPhaseConfig
    rcnn: DetectorPhaseConfig
    checkpoint_every: int
    log_every: int
    num_workers: int
    nproc: int
    device: str
    threads: int = 0  # torch intra-op threads of the detector stages (0: torch's default)


@dataclass(frozen=True)
class DetectorTargetsConfig:
    gt_extra_width: float
    fg_ratio: float
    reg_fg_thresh: float
    cls_fg_thresh: float
    cls_bg_thresh: float
    cls_bg_thresh_lo: float
    hard_bg_ratio: float
    roi_jitter: bool


@dataclass(frozen=True)
class DetectorAugmentConfig:
    rotation: float
    scale: list[float]
    flip: bool
    gt_sampling: bool
    gt_sample_min_points: int
    gt_sample_tries: int
    hard_fraction: float
    hard_max_points: int


@dataclass(frozen=True)
class DetectorProposalConfig:
    pre_nms: int
    post_nms: int
    nms_threshold: float
    split_depth: float
    max_depth: float
    near_fraction: float


@dataclass(frozen=True)
class DetectorOptimConfig:
    div_factor: float
    pct_start: float
    moms: list[float]
    weight_decay: float
    grad_clip: float | None


@dataclass(frozen=True)
class DetectorConfig:
    """The detector's structure and method constants (``detector``), PointRCNN's published values."""

    name: str
    use_confidence: bool
    far_depth: float
    sa_radii: list[list[float]]
    loc_scope: float
    loc_bin_size: float
    num_head_bin: int
    pool_extra_width: float
    rcnn_radii: list[float]
    rcnn_loc_scope: float
    rcnn_loc_bin_size: float
    rcnn_num_head_bin: int
    depth_normalizer: float
    seg_threshold: float
    focal_alpha: float
    focal_gamma: float
    targets: DetectorTargetsConfig
    augment: DetectorAugmentConfig
    train_proposals: DetectorProposalConfig
    test_proposals: DetectorProposalConfig
    score_threshold: float
    final_nms: float
    optim: DetectorOptimConfig
