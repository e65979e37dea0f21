"""Kill a store-writing stage mid-write (SIGKILL) and look at what it leaves: a helper for any stage.

:func:`kill_mid_write` runs ``python -m <stage module> --params <file>`` in a subprocess whose
:class:`pipeline.store.SplitWriter` is slowed down (a pause after each frame it writes) and reports its
first written frames on stdout, then SIGKILLs it while the store is half written: frames are in the
writer's temporary directory, the rename has not happened. The stage code itself is unchanged, so any
stage that writes through :class:`pipeline.store.StoreWriter` can be tested this way.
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

_SCRIPT = """
import runpy, sys, time
import pipeline.store as store
original = store.SplitWriter.write
written = [0]
def slow_write(self, index, **values):
    original(self, index, **values)
    written[0] += 1
    if written[0] == {after}:
        print({mark!r}, flush=True)
    time.sleep({pause})
store.SplitWriter.write = slow_write
sys.argv = [{module!r}, "--params", {params!r}]
runpy.run_module({module!r}, run_name="__main__", alter_sys=True)
"""


def fingerprint(path: Path) -> dict[str, str] | None:
    """``{relative file: sha1}`` of every file under ``path`` (None when ``path`` does not exist)."""
    if not path.exists():
        return None
    return {p.relative_to(path).as_posix(): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file()}  # fmt: skip


def temporaries(out: Path) -> list[Path]:
    """The temporary directories writers of ``out`` leave beside it (``.<name>.tmp-<pid>``)."""
    return sorted(out.parent.glob(f".{out.name}.tmp-*"))


def kill_mid_write(module: str, params: Path, out: Path, after_frames: int = 1, pause: float = 2.0,
                   timeout: float = 240.0) -> int:  # fmt: skip
    """Start stage ``module`` with ``params``, SIGKILL it once it has written ``after_frames`` frames of
    the store ``out`` (into the writer's temporary path beside it); returns the killed process id.

    Asserts that the kill happened mid-write: the process was still running, and its temporary store
    directory exists beside ``out``. (A stage that assembles several stores in a folder of its own
    passes the store being written there, e.g. infer_stereo's ``.disparity.tmp/car.zarr``.)
    """
    script = textwrap.dedent(_SCRIPT).format(after=after_frames, mark=MARK, pause=pause, module=module,
                                             params=str(params))  # fmt: skip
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
        assert (out.parent / f".{out.name}.tmp-{proc.pid}").is_dir(), f"no temporary store of {out} while writing"
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        errors.close()
    return proc.pid
