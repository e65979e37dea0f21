"""Kill a stage mid-write (SIGKILL) and look at what it leaves: a helper for any stage.

:func:`kill_mid_write` runs the stage module's ``main(["--params", <file>, ...])`` in a child process
whose :class:`pipeline.store.SplitWriter` is slowed down (a pause after each frame it writes) and
reports its first written frames to the parent, then SIGKILLs it while the store is half written: frames
are in the writer's temporary directory, the rename has not happened. The stage code itself is
unchanged, so any stage that writes through :class:`pipeline.store.StoreWriter` can be tested this
way; a stage that writes plain files is slowed down at another function (``hook``, e.g. the one that
writes each file) and names the temporary path it must be writing to at the kill.

The children are forked from one server process that has imported the heavy third-party libraries (torch,
numpy, zarr, numba) and nothing of the project: each child imports the hook's module, slows it down and
only then imports the stage, as a fresh interpreter would, without paying for torch's import on every kill.
"""

from __future__ import annotations

import hashlib
import importlib
import multiprocessing
import os
import signal
import sys
import tempfile
import time
from functools import cache
from multiprocessing.connection import Connection
from multiprocessing.context import ForkServerContext
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
MARK = "KILL-ME-NOW"

STORE_WRITE = "pipeline.store:SplitWriter.write"
# imported once by the server the children fork from: third-party only, so that the hook is in place
# before any project module is imported (a stage's `from x import f` then binds the slowed-down f)
PRELOAD = ["numpy", "torch", "zarr", "numba", "cv2", "yaml"]


@cache
def _server() -> ForkServerContext:
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def _slowed_stage(module: str, argv: list[str], hook: str, after: int, pause: float, report: Connection,
                  errors: str) -> None:  # fmt: skip
    """The child: ``module.main(argv)`` with ``hook`` slowed down, ``MARK`` sent after its ``after``-th call."""
    os.chdir(ROOT)
    with open(os.devnull, "w") as null, open(errors, "w") as err:
        os.dup2(null.fileno(), 1)
        os.dup2(err.fileno(), 2)
    import torch

    torch.set_num_threads(1)
    owner_name, _, attr_path = hook.partition(":")
    owner: Any = importlib.import_module(owner_name)
    *parents, attr = attr_path.split(".")
    for name in parents:
        owner = getattr(owner, name)
    original = getattr(owner, attr)
    calls = [0]

    def slow(*args: Any, **kwargs: Any) -> Any:
        result = original(*args, **kwargs)
        calls[0] += 1
        if calls[0] == after:
            report.send(MARK)
        time.sleep(pause)
        return result

    setattr(owner, attr, slow)
    sys.argv = [module, *argv]
    raise SystemExit(importlib.import_module(module).main(argv))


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
    ctx = _server()
    receive, send = ctx.Pipe(duplex=False)
    with tempfile.NamedTemporaryFile("r", suffix=".stderr") as errors:
        proc = ctx.Process(target=_slowed_stage, args=(module, ["--params", str(params), *args], hook, after_frames,
                                                       pause, send, errors.name))  # fmt: skip
        proc.start()
        send.close()
        try:
            try:
                assert receive.poll(timeout), f"{module} wrote no frame within {timeout} s"
                assert receive.recv() == MARK
            except EOFError:
                proc.join()
                raise AssertionError(f"{module} ended (rc {proc.exitcode}) before writing {after_frames} frames:\n"
                                     f"{errors.read()[-3000:]}") from None  # fmt: skip
            assert proc.is_alive(), f"{module} finished before it could be killed"
            assert proc.pid is not None
            written = temporary if temporary is not None else out.parent / f".{out.name}.tmp-{proc.pid}"
            assert written.exists(), f"no temporary {written} of {out} while writing"
            os.kill(proc.pid, signal.SIGKILL)
            proc.join(timeout=30)
            assert proc.exitcode == -signal.SIGKILL
        finally:
            if proc.is_alive():
                proc.kill()
                proc.join()
            receive.close()
    return proc.pid
