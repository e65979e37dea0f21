"""Configuration contracts: params.yaml is the composition of conf/, every group option composes and
loads into the stage schemas, schema violations name the key, and dvc.yaml takes every path from params."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from pipeline.clouds.build import CloudsConfig
from pipeline.detector.config import DetectorConfig, DetectorNetConfig, DetectorTrainConfig
from pipeline.synth.config import SynthConfig
from stages.compose_params import compose
from stages.config import DataConfig, ParamsError, PathsConfig, ProfileConfig, load_section

ROOT = Path(__file__).resolve().parents[1]
GROUPS = sorted(p.name for p in (ROOT / "conf").iterdir() if p.is_dir())


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))


def test_committed_params_is_the_composition_of_conf() -> None:
    committed = (ROOT / "params.yaml").read_text()
    assert committed == compose(conf_dir=ROOT / "conf"), (
        "params.yaml is stale: run `python -m stages.compose_params` and commit it"
    )


def test_design_groups_exist() -> None:
    assert set(GROUPS) >= {"data", "profile", "stereo", "masks", "detector", "ablation"}


@pytest.mark.parametrize(("group", "option"), [(g, o) for g in GROUPS for o in _options(g)])
def test_every_group_option_composes_and_loads(group: str, option: str) -> None:
    overrides = [f"{group}={option}"]
    if (group, option) == ("data", "kitti"):
        overrides.append("data.root=/datasets/kitti/object")
    params = yaml.safe_load(compose(overrides, conf_dir=ROOT / "conf"))
    load_section(params, "paths", PathsConfig)
    load_section(params, "profile", ProfileConfig)
    load_section(params, "profile.detector", DetectorTrainConfig)
    load_section(params, "detector", DetectorConfig)
    load_section(params, "clouds", CloudsConfig)
    data = load_section(params, "data", DataConfig)
    load_section(params, "data.synth", SynthConfig)  # its own loader (stages/config.py: DataConfig.synth)
    assert data.root != "???"
    if group == "data":
        assert data.name == option


def test_unknown_key_and_wrong_type_name_the_key() -> None:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["profile"]["worker"] = 3
    with pytest.raises(ParamsError, match=r"'profile\.worker'.*not in"):
        load_section(params, "profile", ProfileConfig)
    del params["profile"]["worker"]
    params["profile"]["workers"] = "many"
    with pytest.raises(ParamsError, match=r"'profile\.workers'.*'many'"):
        load_section(params, "profile", ProfileConfig)
    with pytest.raises(ParamsError, match="no section 'nothing'"):
        load_section(params, "nothing", ProfileConfig)


def test_kitti_root_is_mandatory() -> None:
    params = yaml.safe_load(compose(["data=kitti"], conf_dir=ROOT / "conf"))
    with pytest.raises(ParamsError, match=r"'data\.root'.*[Mm]issing"):
        load_section(params, "data", DataConfig)


def test_dvc_yaml_paths_come_from_params() -> None:
    dvc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    for name, stage in dvc["stages"].items():
        body = stage.get("do", stage)
        for out in body.get("outs", []) + body.get("metrics", []) + body.get("plots", []):
            path = out if isinstance(out, str) else next(iter(out))
            assert path.startswith("${"), f"stage {name}: output {path} must come from params"
        for dep in body.get("deps", []):
            assert dep.startswith(("${", "pipeline/", "stages/")), f"stage {name}: dependency {dep}"
        text = yaml.safe_dump(body)
        for ref in re.findall(r"\$\{([^}]+)\}", text):
            if ref.startswith(("item", "key")):
                continue
            node = params
            for part in ref.split("."):
                assert part in node, f"stage {name}: ${{{ref}}} is not in params.yaml"
                node = node[part]


def test_a_value_the_library_schema_rejects_names_the_section() -> None:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["clouds"]["source"] = "radar"
    with pytest.raises(ParamsError, match=r"section 'clouds'.*source must be one of"):
        load_section(params, "clouds", CloudsConfig)
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["profile"]["detector"]["sa_npoints"] = [64, 128, 32, 8]
    sizes = load_section(params, "profile.detector", DetectorTrainConfig)  # sizes load; the network checks them
    with pytest.raises(ValueError, match="sa_npoints"):
        DetectorNetConfig.build(["Car"], load_section(params, "detector", DetectorConfig), sizes)
    del params["profile"]["detector"]["threads"]
    with pytest.raises(ParamsError, match=r"'profile\.detector\.threads'.*[Mm]issing"):
        load_section(params, "profile.detector", DetectorTrainConfig)
