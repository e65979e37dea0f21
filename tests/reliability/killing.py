"""Kill a stage mid-write (SIGKILL) and look at what it leaves: a helper for any stage.

:func:`kill_mid_write` runs the stage module's ``main(["--params", <file>, ...])`` in a subprocess
whose :class:`pipeline.store.SplitWriter` is slowed down (a pause after each frame it writes) and
reports its first written frames on stdout, then SIGKILLs it while the store is half written: frames
are in the writer's temporary directory, the rename has not happened. The stage code itself is
unchanged, so any stage that writes through :class:`pipeline.store.StoreWriter` can be tested this
way; a stage that writes plain files is slowed down at another function (``hook``, e.g. the one that
writes each file) and names the temporary path it must be writing to at the kill.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MARK = "KILL-ME-NOW"

STORE_WRITE = "pipeline.store:SplitWriter.write"

_SCRIPT = """
import importlib, sys, time
owner_name, _, attr_path = {hook!r}.partition(":")
owner = importlib.import_module(owner_name)
*parents, attr = attr_path.split(".")
for name in parents:
    owner = getattr(owner, name)
original = getattr(owner, attr)
calls = [0]
def slow(*args, **kwargs):
    result = original(*args, **kwargs)
    calls[0] += 1
    if calls[0] == {after}:
        print({mark!r}, flush=True)
    time.sleep({pause})
    return result
setattr(owner, attr, slow)
argv = ["--params", {params!r}, *{args!r}]
sys.argv = [{module!r}, *argv]
raise SystemExit(importlib.import_module({module!r}).main(argv))
"""


def fingerprint(path: Path) -> dict[str, str] | None:
    """``{relative file: sha1}`` of every file under ``path`` (``{"": sha1}`` for a file; None when
    ``path`` does not exist)."""
    if not path.exists():
        return None
    if path.is_file():
        return {"": hashlib.sha1(path.read_bytes()).hexdigest()}
    return {p.relative_to(path).as_posix(): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file()}  # fmt: skip


def temporaries(out: Path) -> list[Path]:
    """The temporary directories writers of ``out`` leave beside it (``.<name>.tmp-<pid>``)."""
    return sorted(out.parent.glob(f".{out.name}.tmp-*"))


def kill_mid_write(module: str, params: Path, out: Path, after_frames: int = 1, pause: float = 2.0,
                   timeout: float = 240.0, args: tuple[str, ...] = (), hook: str = STORE_WRITE,
                   temporary: Path | None = None) -> int:  # fmt: skip
    """Start stage ``module`` with ``params`` (and ``args``), SIGKILL it once it has written
    ``after_frames`` frames of the store ``out`` (into the writer's temporary path beside it); returns
    the killed process id.

    Asserts that the kill happened mid-write: the process was still running, and its temporary store
    directory exists beside ``out``. (A stage that assembles several stores in a folder of its own
    passes the store being written there, e.g. infer_stereo's ``.disparity.tmp/car.zarr``.)

    ``hook`` (``"module:attribute.path"``) is the function slowed down instead of
    :meth:`SplitWriter.write`: the kill comes in the pause after its ``after_frames``-th call, and then
    ``temporary`` (default: the store writer's ``.<out name>.tmp-<pid>`` beside ``out``) must exist.
    """
    script = textwrap.dedent(_SCRIPT).format(after=after_frames, mark=MARK, pause=pause, module=module,
                                             params=str(params), args=list(args), hook=hook)  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    errors = tempfile.TemporaryFile("w+")
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=errors, text=True)  # fmt: skip
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    try:
        for line in proc.stdout:
            if line.strip() == MARK:
                break
            assert time.monotonic() < deadline, f"{module} wrote no frame within {timeout} s"
        else:
            rc = proc.wait()
            errors.seek(0)
            raise AssertionError(f"{module} ended (rc {rc}) before writing {after_frames} frames:\n"
                                 f"{errors.read()[-3000:]}")
        assert proc.poll() is None, f"{module} finished before it could be killed"
        written = temporary if temporary is not None else out.parent / f".{out.name}.tmp-{proc.pid}"
        assert written.exists(), f"no temporary {written} of {out} while writing"
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        errors.close()
    return proc.pid
