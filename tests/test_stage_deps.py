"""Every DVC stage declares every project module its code runs, and no project module it does not run.

A module a stage imports but does not declare leaves the stage "up to date" after an edit there; a
declared folder with modules the stage never imports re-runs it for unrelated edits.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from tests.stage_deps import ROOT, code_deps, covered, import_closure, package_files, render, stage_modules


def test_every_stage_runs_a_project_module() -> None:
    modules = stage_modules()
    assert set(modules) == set(code_deps()), "every stage's cmd is `python -m stages.<name>`"


def test_deps_cover_every_imported_project_module() -> None:
    deps = code_deps()
    missing = {
        stage: sorted(p for p in import_closure(module) if not covered(p, deps[stage]))
        for stage, module in stage_modules().items()
    }
    missing = {stage: paths for stage, paths in missing.items() if paths}
    assert not missing, f"dvc.yaml deps do not cover the project modules these stages import: {missing}"


def test_deps_name_only_modules_the_stage_imports() -> None:
    extra: dict[str, list[str]] = {}
    for stage, module in stage_modules().items():
        closure = import_closure(module)
        for dep in code_deps()[stage]:
            path = ROOT / dep
            files = [f.relative_to(ROOT).as_posix() for f in path.rglob("*.py")] if path.is_dir() else [dep]
            unused = [f for f in files if f not in closure]
            if unused:
                extra.setdefault(stage, []).extend(unused)
    assert not extra, f"dvc.yaml deps list project modules these stages never import (list files instead): {extra}"


def test_closure_follows_relative_lazy_and_submodule_imports(tmp_path: Path) -> None:
    (tmp_path / "stages").mkdir()
    (tmp_path / "pipeline" / "geo").mkdir(parents=True)
    for path, text in {
        "stages/__init__.py": "",
        "stages/run.py": "from pipeline.geo import boxes\n\ndef main():\n    import pipeline.lazy\n",
        "pipeline/__init__.py": "",
        "pipeline/lazy.py": "",
        "pipeline/unused.py": "",
        "pipeline/geo/__init__.py": "from .frames import rect\n",
        "pipeline/geo/frames.py": "import numpy\nrect = 1\n",
        "pipeline/geo/boxes.py": "from . import frames\n",
    }.items():
        (tmp_path / path).write_text(text)
    assert import_closure("stages.run", tmp_path) == {
        "stages/__init__.py", "stages/run.py", "pipeline/__init__.py", "pipeline/lazy.py",
        "pipeline/geo/__init__.py", "pipeline/geo/frames.py", "pipeline/geo/boxes.py",
    }  # fmt: skip


def test_geometry_imports_no_file_format() -> None:
    """The camera model and geometry never import the KITTI file readers (which import geometry)."""
    from tests.stage_deps import _imported_names

    for path in sorted((ROOT / "pipeline" / "geometry").glob("*.py")):
        module = "pipeline.geometry." + path.stem
        bad = sorted(n for n in _imported_names(path, module) if n.startswith("pipeline.kitti"))
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_dvc_yaml_code_deps_are_current() -> None:
    """``dvc.yaml`` is exactly what ``python -m tests.stage_deps --write`` makes of it."""
    text = (ROOT / "dvc.yaml").read_text()
    assert render(text) == text, "dvc.yaml's code deps are stale or hand-formatted: run `python -m tests.stage_deps --write`"


def test_no_dep_is_an_empty_file() -> None:
    """DVC warns "'<dep>' is empty" on every run for an empty dep file (or a folder without files)."""
    empty = []
    for stage, deps in code_deps().items():
        for dep in deps:
            path = ROOT / dep
            files = [ROOT / f for f in package_files(dep)] if path.is_dir() else [path]
            if not files or any(f.stat().st_size == 0 for f in files):
                empty.append(f"{stage}: {dep}")
    assert not empty, f"empty deps (give an empty __init__.py a module docstring): {empty}"


def test_write_brings_stale_deps_to_the_import_closure(tmp_path: Path) -> None:
    (tmp_path / "stages").mkdir()
    (tmp_path / "pipeline" / "geo").mkdir(parents=True)
    for path, text in {
        "stages/__init__.py": '"""s"""\n',
        "stages/run.py": "from pipeline.geo import boxes\nfrom pipeline import io\n",
        "stages/other.py": "import pipeline.io\n",
        "stages/third.py": "import pipeline.geo.boxes\n",
        "pipeline/__init__.py": '"""p"""\n',
        "pipeline/io.py": "x = 1\n",
        "pipeline/unused.py": "x = 1\n",
        "pipeline/geo/__init__.py": '"""g"""\n',
        "pipeline/geo/boxes.py": "from . import frames\n",
        "pipeline/geo/frames.py": "x = 1\n",
    }.items():
        (tmp_path / path).write_text(text)
    text = """# comment
stages:
  run:
    cmd: python -m stages.run --shard ${item}  # kept
    deps:
      - ${paths.frames}
      - pipeline/geo
      - pipeline/unused.py
    outs:
      - out
  other:
    foreach: [a, b]
    do:
      cmd: python -m stages.other
      outs:
        - ${item}
  third:
    cmd: python -m stages.third
    deps: [pipeline/geo/boxes.py, pipeline/geo/frames.py]
"""
    new = render(text, tmp_path)
    stages = yaml.safe_load(new)["stages"]
    assert stages["run"]["deps"] == [
        "${paths.frames}", "pipeline/__init__.py", "pipeline/io.py", "pipeline/geo",
        "stages/__init__.py", "stages/run.py",
    ]  # fmt: skip
    assert stages["other"]["do"]["deps"] == ["pipeline/__init__.py", "pipeline/io.py", "stages/__init__.py", "stages/other.py"]
    # A package it imports whole becomes one folder entry, though it was written as files.
    assert stages["third"]["deps"] == ["pipeline/__init__.py", "pipeline/geo", "stages/__init__.py", "stages/third.py"]
    assert stages["run"]["outs"] == ["out"] and stages["other"]["do"]["outs"] == ["${item}"]
    assert new.startswith("# comment\n") and "# kept" in new
    assert render(new, tmp_path) == new  # written once, current after
    (tmp_path / "pipeline" / "geo" / "extra.py").write_text("x = 1\n")  # the folder is no longer imported whole
    assert yaml.safe_load(render(new, tmp_path))["stages"]["run"]["deps"][3:5] == [
        "pipeline/geo/__init__.py", "pipeline/geo/boxes.py",
    ]  # fmt: skip
