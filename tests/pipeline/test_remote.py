"""A DVC remote shares the cache between clones: push a completed run of the real synthesize and ingest
stages (tiny profile) to a local-directory remote, clone fresh, ``dvc pull``, and ``dvc repro`` there runs
nothing; the pulled store is byte-identical. S3 / SSH remotes work the same way (docs/beyond-one-machine.md)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from stages.compose_params import compose
from tests.reliability.killing import fingerprint

# the integration tier (tests/tiers.py)
pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
TINY = ["profile=tiny", "data.synth.n_train=2", "data.synth.n_val=1", "data.synth.scale=0.25"]
STAGES = ("synthesize", "ingest")
GIT = ["git", "-c", "user.name=test", "-c", "user.email=test@example.invalid"]


def _run(args: list[str], cwd: Path) -> str:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def _two_stage_project(repo: Path) -> None:
    """This repository's code, conf and DVC config, with a dvc.yaml of its synthesize and ingest stages."""
    for name in ("pipeline", "stages", "conf", ".dvcignore", ".gitignore"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, repo / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, repo / name)
    (repo / ".dvc").mkdir()
    shutil.copy2(ROOT / ".dvc" / "config", repo / ".dvc" / "config")
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    (repo / "dvc.yaml").write_text(yaml.safe_dump({"stages": {s: stages[s] for s in STAGES}}, sort_keys=False))
    (repo / "params.yaml").write_text(compose(TINY, conf_dir=ROOT / "conf"))


@pytest.mark.slow
def test_push_clone_pull_and_nothing_reruns(tmp_path: Path) -> None:
    repo, remote, clone = tmp_path / "repo", tmp_path / "remote", tmp_path / "clone"
    repo.mkdir()
    _two_stage_project(repo)
    _run(["git", "init", "-q"], repo)
    ran = _run(["dvc", "repro"], repo)
    assert all(f"Running stage '{s}'" in ran for s in STAGES), ran
    _run(["dvc", "remote", "add", "-d", "shared", str(remote)], repo)
    _run(["git", "add", "-A"], repo)
    _run([*GIT, "commit", "-qm", "tiny run"], repo)
    pushed = _run(["dvc", "push"], repo)
    assert "pushed" in pushed and any(remote.rglob("*")), pushed

    _run(["git", "clone", "-q", str(repo), str(clone)], tmp_path)
    assert not (clone / "data" / "derived" / "frames.zarr").exists()
    _run(["dvc", "pull"], clone)
    for out in ("data/derived/frames.zarr", "data/raw/synthetic"):
        assert fingerprint(clone / out) == fingerprint(repo / out), out
    assert json.loads(_run(["dvc", "status", "--json"], clone)) == {}
    again = _run(["dvc", "repro"], clone)
    assert "Running stage" not in again, again
    assert _run(["git", "status", "--porcelain"], clone) == ""  # dvc.lock unchanged: the same hashes
