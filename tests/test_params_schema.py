"""Each knob is declared once: every key of params.yaml is read by a field of its section's schema, every
schema field has a key, and no field that conf/ always sets carries a second default in code.

The walk covers the composition of the defaults and of every group option (the keys only some options
set, e.g. ``masks.class_map`` of masks=external, count once one composition sets them). Pure: it composes
conf/ and inspects dataclasses, nothing runs.
"""

from __future__ import annotations

import dataclasses
import shutil
import types
import typing
from functools import cache
from pathlib import Path
from typing import Any

import pytest
import yaml

from pipeline.clouds.build import CloudParams, CloudsConfig
from pipeline.detector.config import (
    AugmentConfig,
    AugmentParams,
    DetectorConfig,
    DetectorNetConfig,
    DetectorTrainConfig,
    NetSizes,
    NetStructure,
    TargetConfig,
)
from pipeline.shards import FanoutConfig
from pipeline.stereo.config import StereoConfig, StereoTrainConfig
from pipeline.synth.config import SynthConfig
from stages.compose_params import compose
from stages.config import (
    DataConfig,
    ExportCloudsConfig,
    MaskGtConfig,
    MasksConfig,
    PathsConfig,
    ProfileConfig,
    SegmentConfig,
    StereoEvalConfig,
    load_section,
)
from stages.depth_gt import DepthGtConfig
from stages.report import ReportConfig
from stages.submission import SubmissionConfig

# one xdist worker composes every option of conf/ (cached in process) once, for every test here
pytestmark = pytest.mark.xdist_group("params_schema")
ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"

# The schema of each params section (dotted key). A section typed as a plain mapping in its parent's
# schema (profile.detector and profile.stereo in ProfileConfig, data.synth in DataConfig) has its own
# entry; a mapping type elsewhere (class_groups, masks.class_map) is a leaf whose keys are data, not knobs.
SCHEMAS: dict[str, Any] = {
    "seed": int,
    "data": DataConfig,
    "data.synth": SynthConfig,
    "profile": ProfileConfig,
    "profile.detector": DetectorTrainConfig,
    "profile.stereo": StereoTrainConfig,
    "stereo": StereoConfig,
    "masks": MasksConfig,
    "clouds": CloudsConfig,
    "detector": DetectorConfig,
    "fanout": FanoutConfig,
    "paths": PathsConfig,
    "class_groups": dict[str, list[str]],
    "depth_gt": DepthGtConfig,
    "mask_gt": MaskGtConfig,
    "stereo_eval": StereoEvalConfig,
    "segment": SegmentConfig,
    "export_clouds": ExportCloudsConfig,
    "submission": SubmissionConfig,
    "report": ReportConfig,
}
# Sections of a library domain whose fields must all be set by conf/ (no defaults in code at all).
NO_DEFAULTS = ("profile.detector", "clouds", "detector")


def _options() -> list[list[str]]:
    runs: list[list[str]] = [[]]
    for group in sorted(p.name for p in CONF.iterdir() if p.is_dir()):
        for option in sorted(p.stem for p in (CONF / group).glob("*.yaml")):
            runs.append([f"{group}={option}"] + (["data.root=/datasets/kitti"] if (group, option) == ("data", "kitti") else []))
    return runs


@cache
def _compositions() -> tuple[dict[str, Any], ...]:
    return tuple(yaml.safe_load(compose(o, conf_dir=CONF)) for o in _options())


def _unwrap(tp: Any) -> Any:
    """``X | None`` -> ``X``."""
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _has_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _walk(node: Any, schema: Any, key: str, keys: set[str], undeclared: set[str]) -> None:
    """Record every params key under ``key`` (``keys``), those no schema field reads (``undeclared``)."""
    keys.add(key)
    schema = _unwrap(SCHEMAS.get(key, schema))
    if not (dataclasses.is_dataclass(schema) and isinstance(node, dict)):
        return  # a leaf value (or a mapping of data, such as class_groups)
    hints = typing.get_type_hints(schema)
    names = {f.name for f in dataclasses.fields(schema)}
    for k, v in node.items():
        if k not in names:
            undeclared.add(f"{key}.{k}")
        else:
            _walk(v, hints[k], f"{key}.{k}", keys, undeclared)


def _schema_fields(schema: Any, key: str, out: dict[str, dataclasses.Field[Any]]) -> None:
    """Every field of ``schema`` and its nested schemas, by dotted params key."""
    schema = _unwrap(SCHEMAS.get(key, schema))
    if not dataclasses.is_dataclass(schema):
        return
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        out[f"{key}.{f.name}"] = f
        _schema_fields(hints[f.name], f"{key}.{f.name}", out)


def _scan() -> tuple[list[set[str]], set[str]]:
    per_run, undeclared = [], set()
    for params in _compositions():
        keys: set[str] = set()
        for top, node in params.items():
            if top not in SCHEMAS:
                undeclared.add(top)
                continue
            _walk(node, SCHEMAS[top], top, keys, undeclared)
        per_run.append(keys)
    return per_run, undeclared


def test_every_params_key_is_read_by_a_schema_field() -> None:
    _, undeclared = _scan()
    assert not undeclared, f"params keys no schema dataclass declares (dead or undeclared knobs): {sorted(undeclared)}"


def test_every_schema_field_has_a_params_key() -> None:
    per_run, _ = _scan()
    anywhere = set().union(*per_run)
    fields: dict[str, dataclasses.Field[Any]] = {}
    for top, schema in SCHEMAS.items():
        if "." not in top:
            _schema_fields(schema, top, fields)
    missing = sorted(k for k in fields if k not in anywhere)
    assert not missing, f"schema fields no composition of conf/ sets (knobs declared only in code): {missing}"


def _value(params: dict[str, Any], key: str) -> Any:
    node: Any = params
    for part in key.split("."):
        node = node[part]
    return node


def test_no_field_carries_a_second_different_default_in_code() -> None:
    """conf/ is the one source of a value: a default in code that differs from what params.yaml sets is a
    second truth (it would silently apply to any run without the key). The library's own schemas of the
    detector and the clouds hold no defaults at all."""
    params = _compositions()[0]
    per_run, _ = _scan()
    fields: dict[str, dataclasses.Field[Any]] = {}
    for top, schema in SCHEMAS.items():
        if "." not in top:
            _schema_fields(schema, top, fields)
    differ = {}
    for k, f in fields.items():
        if k.startswith("data.synth."):
            continue  # the synthetic world's own defaults: data=kitti composes `synth: {}` and relies on them
        if f.default is not dataclasses.MISSING and k in per_run[0]:
            conf_value = _value(params, k)
            if f.default != conf_value and not (isinstance(conf_value, list) and list(f.default or []) == conf_value):
                differ[k] = (f.default, conf_value)
        elif f.default_factory is not dataclasses.MISSING and k in per_run[0]:
            made = f.default_factory()
            if not dataclasses.is_dataclass(made) and list(made) != list(_value(params, k)) and made != _value(params, k):
                differ[k] = (made, _value(params, k))
    assert not differ, f"defaults in code unlike params.yaml (code, params.yaml): {differ}"
    for top in NO_DEFAULTS:
        sub: dict[str, dataclasses.Field[Any]] = {}
        _schema_fields(SCHEMAS[top], top, sub)
        assert not [k for k, f in sub.items() if _has_default(f)], f"{top}: the library's schema holds no defaults"


def test_the_walk_finds_a_dead_knob_and_an_undeclared_field() -> None:
    """The checks above can fail: a key without a field and a field without a key are both found."""
    params = _compositions()[0]
    keys: set[str] = set()
    undeclared: set[str] = set()
    _walk({**params["detector"], "dead_knob": 1}, DetectorConfig, "detector", keys, undeclared)
    assert undeclared == {"detector.dead_knob"}
    assert "detector.targets.fg_ratio" in keys and "detector.augment.flip" in keys
    trimmed = {k: v for k, v in params["clouds"].items() if k != "ground_tau"}
    keys = set()
    _walk(trimmed, CloudsConfig, "clouds", keys, set())
    assert "clouds.ground_tau" not in keys


def test_library_objects_are_built_from_the_sections_without_a_field_copied_by_hand() -> None:
    """Each library object's fields are those of its section parts: a knob added to a part reaches it."""
    names = {f.name for f in dataclasses.fields(DetectorNetConfig)}
    assert names == {"classes"} | {f.name for f in dataclasses.fields(NetStructure)} | {
        f.name for f in dataclasses.fields(NetSizes)}
    params = _compositions()[0]
    det = load_section(params, "detector", DetectorConfig)
    train = load_section(params, "profile.detector", DetectorTrainConfig)
    net = DetectorNetConfig.build(("Car",), det, train)
    for f in dataclasses.fields(NetStructure):
        assert getattr(net, f.name) == getattr(det, f.name)
    for f in dataclasses.fields(NetSizes):
        assert getattr(net, f.name) == getattr(train, f.name)
    assert set(net.as_dict()) == names and DetectorNetConfig.from_dict(net.as_dict()) == net
    targets, augment = TargetConfig.build(det, train), AugmentConfig.build(det, train)
    assert targets.rois_per_frame == train.rois_per_frame and targets.fg_ratio == det.targets.fg_ratio
    assert augment.gt_sample_range == train.gt_sample_range and augment.scale == det.augment.scale
    clouds = load_section(params, "clouds", CloudsConfig)
    assert set(clouds.construction()) == {f.name for f in dataclasses.fields(CloudParams)}


def test_a_new_detector_knob_needs_its_conf_group_and_its_dataclass_only(tmp_path: Path) -> None:
    """Adding ``detector.augment.jitter``: a line in conf/detector/pointrcnn.yaml and a field of the
    ``augment`` part; it composes into params and loads, and the stage that reads it already declares the
    whole section to DVC (``params: detector``)."""
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    group = conf / "detector" / "pointrcnn.yaml"
    group.write_text(group.read_text().replace("  flip: true", "  flip: true\n  jitter: 0.05", 1))
    params = yaml.safe_load(compose(conf_dir=conf))
    assert params["detector"]["augment"]["jitter"] == 0.05
    # without its field the key is refused: the dataclass is where the knob is declared
    with pytest.raises(ValueError, match=r"detector\.augment\.jitter"):
        load_section(params, "detector", DetectorConfig)
    # with it (the field a developer adds to AugmentParams, made on the fly here): loaded, typed
    part = dataclasses.make_dataclass("AugmentParams", [("jitter", float)], bases=(AugmentParams,), frozen=True)
    section = dataclasses.make_dataclass("DetectorConfig", [("augment", part)], bases=(DetectorConfig,), frozen=True)
    det = load_section(params, "detector", section)
    assert det.augment.jitter == 0.05 and det.augment.flip is True
    # the library object takes every field of its part by name (AugmentConfig.build: no list to extend)
    assert [f.name for f in dataclasses.fields(AugmentConfig)][:-1] == [f.name for f in dataclasses.fields(AugmentParams)]
    dvc = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    assert {"detector", "profile.detector"} <= set(dvc["train_detector"]["do"]["params"])
