"""Static checks of the library: mypy (typed `pipeline/`) and ruff, as configured in pyproject.toml."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# the integration tier (tests/tiers.py); an xdist group that starts early (tests/conftest.py): mypy without
# its cache (a fresh clone) takes about half a minute
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("static")]
ROOT = Path(__file__).resolve().parents[1]


def test_pipeline_type_checks() -> None:
    proc = subprocess.run([sys.executable, "-m", "mypy", "pipeline"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:]


def test_ruff_clean() -> None:
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    proc = subprocess.run([ruff, "check", "pipeline", "stages", "tests", "benchmarks"], cwd=ROOT,
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:]
