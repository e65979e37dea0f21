"""The test tiers cannot rot: every test that starts a process, runs `dvc`/`git`/`torchrun` or a whole stage
is marked `integration` (tests/tiers.py reads it from the sources), so `-m "not integration"` is the fast tier
of pure functions; and the README's test command runs both tiers with the module fixtures built once."""

from __future__ import annotations

import re
import textwrap
import tomllib
from pathlib import Path

from tests.tiers import ROOT, integration_tests, is_marked, parse, reasons


def test_every_test_that_starts_a_process_or_runs_dvc_or_a_stage_is_marked_integration() -> None:
    tests = integration_tests()
    unmarked = {name: why for name, (marked, why) in tests.items() if not marked}
    assert unmarked == {}, "mark these @pytest.mark.integration (or the module's pytestmark):\n" + "\n".join(
        f"{name}: {'; '.join(why)}" for name, why in unmarked.items()
    )
    # the smoke run, the kill tests and torchrun are among them (the scan sees them at all)
    assert {
        "tests/pipeline/test_smoke_pipeline.py::test_second_repro_runs_nothing",
        "tests/reliability/test_kill_during_write.py::test_ingest_killed_mid_write",
        "tests/detector/test_detector_stages.py::test_training_under_torchrun_with_two_gloo_processes",
    } <= {name for name, (_, why) in tests.items() if why}


def _write(folder: Path, name: str, source: str) -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(source))
    return path


def _verdicts(path: Path) -> dict[str, tuple[bool, bool]]:
    """``{test name: (integration by its sources, marked integration)}`` of the test module ``path``."""
    mod = parse(path)
    return {n: (bool(reasons(mod, f)), is_marked(mod, f)) for n, f in mod.functions.items() if n.startswith("test_")}


def test_the_scan_follows_helpers_fixtures_and_imports_and_reads_both_kinds_of_mark(tmp_path: Path) -> None:
    _write(tmp_path, "spawner.py", """
        import subprocess

        def launch(cmd):
            return subprocess.run(cmd)
    """)  # fmt: skip
    path = _write(tmp_path, "test_mixed.py", """
        import importlib
        import sys

        import pytest
        from spawner import launch

        from stages import ingest
        from stages.config import load_section


        def _dvc(*args):
            return launch(["dvc", *args])


        @pytest.fixture(scope="module")
        def built(tmp_path_factory):
            for stage in (ingest,):
                stage.main(["--params", "p.yaml"])


        @pytest.fixture
        def project(built):
            return built


        def test_pure():
            assert load_section is not None


        def test_helper_runs_dvc():
            _dvc("status")


        def test_via_fixture(project):
            assert project is None


        def test_python_command():
            cmd = [sys.executable, "-c", "pass"]
            assert cmd


        def test_import_module_main():
            importlib.import_module("stages.report").main([])


        def test_one_worker():
            load_section(workers=1)


        def test_a_pool_of_workers():
            load_section(workers=2)


        @pytest.mark.integration
        def test_marked():
            _dvc("repro")
    """)  # fmt: skip
    assert _verdicts(path) == {
        "test_pure": (False, False),
        "test_helper_runs_dvc": (True, False),
        "test_via_fixture": (True, False),
        "test_python_command": (True, False),
        "test_import_module_main": (True, False),
        "test_one_worker": (False, False),
        "test_a_pool_of_workers": (True, False),
        "test_marked": (True, True),
    }
    whole = _write(tmp_path, "test_whole.py", """
        import os

        import pytest

        pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("w")]


        def test_fork():
            os.fork()
    """)  # fmt: skip
    assert _verdicts(whole) == {"test_fork": (True, True)}


def _readme_test_command() -> str:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```bash\n(.+?)\n```", text.split("\n## ", 2)[1])[1]


def test_the_readme_command_runs_both_tiers_with_the_groups_held_together() -> None:
    """Both tiers: only `slow` is deselected; --dist loadgroup keeps an xdist_group (a module fixture built
    once: the smoke project, the kill world, ...) on one worker."""
    command = _readme_test_command()
    assert '-m "not slow"' in command and "integration" not in command
    assert "--dist loadgroup" in command and "-n 2" in command
    markers = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]["markers"]
    assert any(m.startswith("integration:") for m in markers)
