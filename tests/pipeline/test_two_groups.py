"""Both class groups of the paper (`profile.stereo_groups=[car,ped_cyc]`, as `profile=paper` trains):
a real `dvc repro` on tiny data trains a stereo network and a detector per group, and the evaluation
merges the groups' detections into one table of Car, Pedestrian and Cyclist."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from pipeline.detector.model import load_detector
from stages.compose_params import compose

# the integration tier (tests/tiers.py)
pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
TINY = ["profile=tiny", "data.synth.n_train=4", "data.synth.n_val=3", "data.synth.n_test=1", "data.synth.scale=0.25",
        "clouds.source=lidar", "profile.stereo_groups=[car,ped_cyc]"]  # fmt: skip


@pytest.mark.slow  # a second whole-graph run (about 2 minutes); the default suite has the one-group smoke run
def test_two_class_groups_train_and_detect_separately_and_evaluate_together(tmp_path: Path) -> None:
    repo = tmp_path / "project"
    repo.mkdir()
    for name in ("pipeline", "stages", "conf", "dvc.yaml", ".dvc", ".dvcignore", ".gitignore"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, repo / name, ignore=shutil.ignore_patterns("__pycache__", "tmp", "cache", "config.local"))
        else:
            shutil.copy2(src, repo / name)
    (repo / "params.yaml").write_text(compose(TINY, conf_dir=ROOT / "conf"))
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    for cmd in (["git", "init", "-q"], ["dvc", "repro"]):
        proc = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, f"{cmd} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    for group in ("car", "ped_cyc"):
        assert (repo / "data/models/stereo" / f"{group}.pt").is_file()
        assert (repo / "data/derived/detections" / f"{group}.zarr").is_dir()
    _, car = load_detector(repo / "data/models/detector/car.pt")
    _, ped_cyc = load_detector(repo / "data/models/detector/ped_cyc.pt")
    assert car["classes"] == ["Car"] and ped_cyc["classes"] == ["Pedestrian", "Cyclist"]
    stereo = json.loads((repo / "data/metrics/stereo.json").read_text())
    assert stereo["group"] == "car" and set(stereo["groups"]) == {"car", "ped_cyc"}
    assert stereo["groups"]["ped_cyc"]["classes"] == ["Pedestrian", "Cyclist"]
    detection = json.loads((repo / "data/metrics/detection.json").read_text())
    assert detection["groups"] == ["car", "ped_cyc"]
    assert detection["classes"] == ["Car", "Pedestrian", "Cyclist"]
    assert set(detection["n_valid_gt"]) == set(detection["ap"]) == {"Car", "Pedestrian", "Cyclist"}
    merged = sorted((repo / "data/derived/detections").glob("*_txt"))
    assert [p.name for p in merged] == ["car_txt", "ped_cyc_txt"]
