"""The studies of conf/study: `-S study=ped_cyc` (the paper's Table III) trains the pedestrian and cyclist
group alone, on data with more of them, its detector sampling the foreground first, and reaches every stage
from the data on; the default is no study."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import yaml

from pipeline.report.experiments import flatten
from stages.compose_params import compose
from tests.stage_params import stages_reached


@cache
def _params(*overrides: str) -> dict[str, Any]:
    return yaml.safe_load(compose(list(overrides)))


def test_the_default_is_no_study() -> None:
    assert _params("study=none") == _params()


def test_ped_cyc_is_the_group_alone_on_data_with_more_pedestrians_and_cyclists() -> None:
    default, study = _params(), _params("study=ped_cyc")
    assert study["profile"]["stereo_groups"] == ["ped_cyc"] and default["profile"]["stereo_groups"] == ["car"]
    synth, base = study["data"]["synth"], default["data"]["synth"]
    for cls in ("pedestrians", "cyclists"):
        assert synth[f"{cls}_min"] > base[f"{cls}_min"] and synth[f"{cls}_max"] > base[f"{cls}_max"]
    changed = {k for k, v in flatten(study).items() if flatten(default).get(k) != v}
    assert changed == {"profile.stereo_groups", "detector.foreground_share", "profile.detector.rcnn.epochs",
                       *(f"data.synth.{c}_{m}" for c in ("pedestrians", "cyclists") for m in ("min", "max"))}  # fmt: skip
    # the group's detector samples its points from the foreground first (the car default does not)
    assert study["detector"]["foreground_share"] == 0.5 and default["detector"]["foreground_share"] == 0.0
    # and trains its RCNN 44 epochs against the car's 28 at cpu_small (conf/study_profile/ped_cyc_cpu_small.yaml)
    assert (study["profile"]["detector"]["rcnn"]["epochs"], default["profile"]["detector"]["rcnn"]["epochs"]) == (44, 28)
    reached = stages_reached(default, study)  # by params (ingest and the others follow synthesize by their deps)
    assert {"synthesize", "train_stereo@ped_cyc", "train_detector@ped_cyc", "evaluate"} <= reached
    lidar = _params("study=ped_cyc", "clouds=lidar")  # a row of Table III's decomposition composes
    assert lidar["clouds"]["source"] == "lidar" and lidar["profile"]["stereo_groups"] == ["ped_cyc"]


def test_a_study_schedule_applies_to_its_profile_only() -> None:
    """conf/study_profile/<study>_<profile> changes that profile's schedule; another profile keeps its own."""
    for profile in ("paper", "tiny"):
        alone, study = _params(f"profile={profile}"), _params(f"profile={profile}", "study=ped_cyc")
        assert study["profile"]["detector"] == alone["profile"]["detector"], profile
    # a command-line value still wins over the study's
    assert _params("study=ped_cyc", "profile.detector.rcnn.epochs=3")["profile"]["detector"]["rcnn"]["epochs"] == 3
    # every option of the group names a study and a profile that exist
    conf = Path(__file__).resolve().parents[1] / "conf"
    for path in (conf / "study_profile").glob("*.yaml"):
        matches = [p.stem for p in (conf / "profile").glob("*.yaml") if path.stem.endswith("_" + p.stem)]
        assert len(matches) == 1, path.name
        study = path.stem[: -len(matches[0]) - 1]
        assert (conf / "study" / f"{study}.yaml").is_file(), path.name
