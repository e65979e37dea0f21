"""Expensive test fixtures built once per test run, whatever the number of xdist workers.

:func:`built_once` builds a folder under the run's temporary root (the folder every xdist worker's basetemp
sits in), under a file lock: the first worker to ask builds it, the others wait for it and reuse it. The
folder is then read-only by convention: a test that changes a project works on :func:`copy_project` of it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from filelock import FileLock


def run_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The temporary folder of this test run that every xdist worker shares (its basetemp's parent under
    xdist; the basetemp itself in a run without workers)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def built_once(tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]) -> Path:
    """``run_root/name``, made by ``build(folder)`` the first time any worker asks for it in this run."""
    root = run_root(tmp_path_factory)
    folder, done = root / name, root / f"{name}.built"
    with FileLock(str(root / f"{name}.lock")):
        if not done.exists():
            if folder.exists():  # a build that failed in another worker: start again
                shutil.rmtree(folder)
            folder.mkdir()
            build(folder)
            done.touch()
    return folder


def _numba_key(folder: Path) -> str:
    """numba's cache subfolder for the sources in ``folder`` (numba.core.caching: the folder's name and the
    SHA1 of its absolute path)."""
    path = os.path.abspath(folder)
    return f"{os.path.basename(path)}_{hashlib.sha1(path.encode()).hexdigest()}"


def seed_numba_cache(src: Path, dst: Path) -> int:
    """Copy the numba cache of project ``src`` (``.cache/numba``) into project ``dst``, each source folder's
    entries under ``dst``'s key, so ``dst``'s stages load what ``src`` compiled (the sources must be copies
    with the same modification times, as :func:`shutil.copytree` makes them). Returns the folders copied."""
    cache, target = src / ".cache" / "numba", dst / ".cache" / "numba"
    copied = 0
    for folder in [src / "pipeline", *(p for p in (src / "pipeline").rglob("*") if p.is_dir())]:
        old = cache / _numba_key(folder)
        if old.is_dir():
            shutil.copytree(old, target / _numba_key(dst / folder.relative_to(src)), dirs_exist_ok=True)
            copied += 1
    return copied


def copy_project(src: Path, dst: Path) -> Path:
    """A working copy of the project ``src`` (git, DVC cache and outputs) at ``dst``, without DVC's
    machine-local state (``.dvc/tmp``: locks, the hash cache keyed by inode).

    numba keys its on-disk cache (``.cache/numba``) by the absolute path of each source folder; the copy's
    entries are renamed to the copy's paths, so its stages load the kernels ``src`` compiled."""
    shutil.copytree(src, dst, symlinks=True, ignore=lambda d, names: ["tmp"] if Path(d) == src / ".dvc" else [])
    cache = dst / ".cache" / "numba"
    if cache.is_dir():
        for folder in [src / "pipeline", *(p for p in (src / "pipeline").rglob("*") if p.is_dir())]:
            old = cache / _numba_key(folder)
            if old.is_dir():
                old.rename(cache / _numba_key(dst / folder.relative_to(src)))
    return dst
