"""Typed views of ``params.yaml``: one dataclass per params section, checked at load.

``params.yaml`` is the Hydra composition of ``conf/`` (``dvc exp run`` writes it). A stage loads the
sections it reads with :func:`load_section`; an unknown key or a value of the wrong type is an error
that names the key, before any work is done.

Each knob is declared once. A section that belongs to one library domain has the library's dataclass as
its schema: ``data.synth`` is :class:`pipeline.synth.config.SynthConfig` (loaded on its own by the stages that
read it, ``load_section(params, "data.synth", SynthConfig)``), ``clouds`` is
:class:`pipeline.clouds.build.CloudsConfig`, ``detector`` and ``profile.detector`` are
:class:`pipeline.detector.config.DetectorConfig` and :class:`~pipeline.detector.config.DetectorTrainConfig`
(loaded on their own by the detector stages), ``stereo`` and ``profile.stereo`` are
:class:`pipeline.stereo.config.StereoConfig` and :class:`~pipeline.stereo.config.StereoTrainConfig`
(loaded on their own by the stereo stages),
``fanout`` is :class:`pipeline.shards.FanoutConfig`. This module holds the loaders and the schemas of the
cross-cutting sections (paths, data, profile, masks, ...). Class groups are looked up through
:func:`read_class_group` (:mod:`pipeline.classes`).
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

from pipeline.classes import ClassGroupError, group_classes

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
    logs_dir: str
    metrics_dir: str
    plots_dir: str
    stereo_models: str
    checkpoints_dir: str
    seg_model: str
    clouds_dir: str
    export_dir: str
    detector_models: str
    detections_dir: str
    detection_results: str


@dataclass(frozen=True)
class DataConfig:
    name: str
    root: str
    splits: list[str]
    # the synthetic world's knobs: schema pipeline.synth.config.SynthConfig, loaded by the stages that read them
    # (load_section(params, "data.synth", ...)), so the other stages do not import it, nor re-run on its edits
    synth: dict[str, Any]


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
    focus_crop: float  # probability of a crop centred on a pixel of focus_classes (0: uniform crops only)
    focus_classes: list[str]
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
    # the stereo network's size and schedule: schema pipeline.stereo.config.StereoTrainConfig, loaded by the
    # stereo stages (load_section(params, "profile.stereo", ...)), so the other stages do not import it
    stereo: dict[str, Any]
    seg: SegTrainConfig
    # the detector's sizes and schedule: schema pipeline.detector.config.DetectorTrainConfig, loaded by the
    # detector stages (load_section(params, "profile.detector", ...)), so the other stages do not import it
    detector: dict[str, Any]


@dataclass(frozen=True)
class SgbmParams:
    """OpenCV StereoSGBM settings of the classical baseline (``stereo_eval.sgbm``), chosen on train."""

    num_disparities: int
    block_size: int
    p1_scale: int  # P1 = p1_scale * channels * block_size ** 2
    p2_scale: int
    uniqueness_ratio: int
    disp12_max_diff: int
    speckle_window_size: int
    speckle_range: int
    mode: str  # sgbm | hh | sgbm_3way


@dataclass(frozen=True)
class StereoEvalConfig:
    gt: str
    far_depth: float
    confidence_bin: float
    d1_abs_px: float  # KITTI 2015 D1: outlier when the error exceeds both thresholds
    d1_rel: float
    distance_bands: list[float]  # m, confidence per band
    sgbm: SgbmParams


@dataclass(frozen=True)
class MasksConfig:
    name: str
    store: str
    run_segment: list[str]  # [learned]: stage segment@learned runs
    run_external: list[str]  # [external]: stage masks_external@external runs
    external_dir: str | None  # masks=external: folder of <frame id>.png Cityscapes train-id maps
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


def read_class_groups(params: dict[str, Any]) -> dict[str, list[str]]:
    """Every class group of params ``class_groups`` (group name -> class names), each checked."""
    groups = params.get("class_groups")
    if not isinstance(groups, dict):
        raise ParamsError("params.yaml has no section 'class_groups'")
    return {g: read_class_group(params, g) for g in groups}


def read_class_group(params: dict[str, Any], group: str) -> list[str]:
    """The class names of ``class_groups.<group>`` (a non-empty list of strings): the one lookup of a
    class group in every stage (:func:`pipeline.classes.group_classes`)."""
    groups = params.get("class_groups")
    if not isinstance(groups, dict):
        raise ParamsError("params.yaml has no section 'class_groups'")
    try:
        return group_classes(groups, group)
    except ClassGroupError as err:
        raise ParamsError(str(err)) from None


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
    except ValueError as exc:  # a value the schema's own checks (``__post_init__``) reject
        raise ParamsError(f"params section '{key}' ({schema.__name__}): {exc}") from None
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
