"""Repository contracts: CI runs the README's test command, DVC never phones home, pins are exact."""

from __future__ import annotations

import configparser
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    first = text.split("\n## ", 2)[1]  # the first section after the title
    return re.findall(r"```bash\n(.+?)\n```", first)


def test_readme_first_section_has_exactly_two_commands() -> None:
    commands = _readme_commands()
    assert len(commands) == 2
    assert commands[0].endswith("dvc repro") and "pytest" in commands[1]
    assert all("DVC_NO_ANALYTICS=1" in c for c in commands)


def test_ci_runs_the_readme_test_command() -> None:
    assert _readme_commands()[1] in (ROOT / ".ci" / "run").read_text().splitlines()


def test_dvc_config_is_offline_and_uses_hydra() -> None:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / ".dvc" / "config")
    assert cfg["core"]["analytics"] == "false" and cfg["core"]["check_update"] == "false"
    assert cfg["hydra"]["enabled"] == "true" and cfg["hydra"]["config_dir"] == "conf"


def test_dependencies_are_pinned_exactly() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"] + project["optional-dependencies"]["dev"]
    assert all(re.fullmatch(r"[A-Za-z0-9_.\-]+==[0-9][0-9A-Za-z.]*", d) for d in deps), deps
    assert "torch==2.13.0" in deps
    assert not any(d.startswith("torchvision") for d in deps)
    lock = (ROOT / "requirements.lock").read_text().splitlines()
    assert "torch==2.13.0" in lock
