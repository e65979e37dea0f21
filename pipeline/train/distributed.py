"""Device selection, DistributedDataParallel plumbing and the ``torchrun`` launcher for training stages.

A training stage runs as one process, or as N processes under ``torchrun`` (which sets ``RANK``,
``LOCAL_RANK`` and ``WORLD_SIZE``). :func:`run_maybe_distributed` lets a stage do either from the same
entry point: with ``nproc > 1`` outside ``torchrun`` it re-runs the current module (or script) under
``python -m torch.distributed.run`` and waits; otherwise it calls the stage's function in-process.
Inside the workers, :func:`init_distributed` joins the process group (gloo on CPU, NCCL when the model
runs on CUDA) and picks ``cuda:LOCAL_RANK`` as the device of each rank.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

_STOP_GRACE_S = 15.0  # seconds torchrun gets to stop its workers before it is killed


@dataclass(frozen=True)
class DistContext:
    """Where this process stands: its rank among ``world_size`` processes and its device."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    owns_group: bool  # True when init_distributed created the process group (and must destroy it)

    @property
    def is_main(self) -> bool:
        """Rank 0: the only rank that writes checkpoints and logs."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def inside_torchrun() -> bool:
    """True in a process started by ``torchrun`` / ``torch.distributed.run``."""
    return "LOCAL_RANK" in os.environ and "WORLD_SIZE" in os.environ


def is_main_process() -> bool:
    """True on rank 0 or in a single process (from torchrun's ``RANK``; valid after fit returns)."""
    return int(os.environ.get("RANK", "0")) == 0


def print_main(*args: Any, **kwargs: Any) -> None:
    """``print`` on rank 0 or in a single process only: under torchrun every rank runs the stage's
    code, and a line printed by each would appear once per rank in the log."""
    if is_main_process():
        print(*args, **{"flush": True, **kwargs})


def select_device(request: str | torch.device = "cpu", local_rank: int = 0) -> torch.device:
    """The torch device for ``request``: "cpu" (default), "cuda", "cuda:i", or "auto".

    "auto" is CUDA when available, else CPU. "cuda" asks for CUDA and is an error without it; under
    DDP a bare "cuda" means ``cuda:local_rank`` (one GPU per process), and a rank beyond the GPUs
    this machine has is an error naming both (rather than torch's "invalid device ordinal" later).
    """
    request = str(request)
    if request == "auto":
        request = "cuda" if torch.cuda.is_available() else "cpu"
    if request == "cpu":
        return torch.device("cpu")
    if request.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"device {request!r} requested but CUDA is not available")
        dev = torch.device(f"cuda:{local_rank}") if request == "cuda" else torch.device(request)
        count = torch.cuda.device_count()
        if dev.index is not None and dev.index >= count:
            rank = f" for LOCAL_RANK {local_rank}" if request == "cuda" else ""
            raise ValueError(f"device {str(dev)!r} requested{rank} but this machine has {count} CUDA device(s): "
                             "start at most one process per GPU (the profile's nproc)")  # fmt: skip
        return dev
    raise ValueError(f"unknown device {request!r}: use 'cpu', 'cuda', 'cuda:<i>' or 'auto'")


def init_distributed(device: str | torch.device = "cpu") -> DistContext:
    """Join the process group when started with ``WORLD_SIZE > 1``; a single-process context otherwise.

    The backend is NCCL when the device is CUDA and gloo on CPU. An existing process group is reused.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    dev = select_device(device, local_rank)
    if world_size <= 1:
        return DistContext(0, 1, 0, dev, owns_group=False)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    owns = not dist.is_initialized()
    if owns:
        dist.init_process_group(backend="nccl" if dev.type == "cuda" else "gloo")
    return DistContext(dist.get_rank(), dist.get_world_size(), local_rank, dev, owns_group=owns)


@contextmanager
def distributed_context(device: str | torch.device = "cpu") -> Iterator[DistContext]:
    """:func:`init_distributed` for a block; at its end a barrier, then leave a group created here.

    When the block raises there is no barrier (the other ranks may be gone): the group is just left.
    """
    ctx = init_distributed(device)
    try:
        yield ctx
    except BaseException:
        if ctx.owns_group:
            dist.destroy_process_group()
        raise
    if ctx.distributed:
        dist.barrier()
        if ctx.owns_group:
            dist.destroy_process_group()


def all_reduce_mean(values: Sequence[float], ctx: DistContext) -> list[float]:
    """The mean over ranks of each value (the values themselves in a single process)."""
    if not ctx.distributed or not values:
        return [float(v) for v in values]
    buf = torch.tensor(list(values), dtype=torch.float64, device=ctx.device)
    dist.all_reduce(buf, op=dist.ReduceOp.SUM)
    return (buf / ctx.world_size).tolist()


def broadcast_from_main(obj: Any, ctx: DistContext) -> Any:
    """Rank 0's ``obj`` on every rank (picklable objects)."""
    if not ctx.distributed:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0, device=ctx.device if ctx.device.type == "cuda" else None)
    return box[0]


def current_program() -> tuple[list[str], list[str]]:
    """How this process was started: (["-m", module] or [script], its arguments)."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:
        return ["-m", spec.name.removesuffix(".__main__")], sys.argv[1:]
    return [sys.argv[0]], sys.argv[1:]


def torchrun_command(
    nproc: int, program: Sequence[str], args: Sequence[str], master_port: int | None = None
) -> list[str]:
    """The ``python -m torch.distributed.run`` command line running ``program args`` in ``nproc`` processes.

    ``program`` is ``["-m", module]`` or ``[script]``. A ``--`` separates the program's arguments so
    torchrun never reads them as its own (it rejects e.g. ``--log`` as an ambiguous abbreviation);
    torchrun drops that ``--``. Without ``master_port`` the rendezvous is ``--standalone`` (torchrun
    picks a free port), else a static one on 127.0.0.1:master_port.
    """
    if master_port is None:
        rendezvous = ["--standalone"]
    else:
        rendezvous = ["--nnodes", "1", "--master_addr", "127.0.0.1", "--master_port", str(master_port)]
    launcher = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", str(nproc)]
    return [*launcher, *rendezvous, *program, "--", *args]


def run_maybe_distributed(
    nproc: int,
    main: Callable[[], object],
    program: tuple[Sequence[str], Sequence[str]] | None = None,
    master_port: int | None = None,
    timeout: float | None = None,
) -> int:
    """Run ``main`` here, or re-run the current program under torchrun with ``nproc`` processes.

    In-process when ``nproc == 1`` or already inside torchrun (returns 0 after ``main()``). Otherwise
    launches ``program`` = (entry, args) (default :func:`current_program`: the module or script now
    running, with the same arguments) and returns torchrun's exit status; the workers then take the
    in-process branch. Each worker gets ``OMP_NUM_THREADS`` = CPUs / nproc unless set. After
    ``timeout`` seconds torchrun is stopped (SIGTERM, which it forwards to its workers, then SIGKILL)
    and ``subprocess.TimeoutExpired`` raised.
    """
    if nproc < 1:
        raise ValueError(f"nproc must be >= 1, got {nproc}")
    if nproc == 1 or inside_torchrun():
        main()
        return 0
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // nproc)))
    entry, args = program if program is not None else current_program()
    proc = subprocess.Popen(torchrun_command(nproc, entry, args, master_port), env=env)
    try:
        return proc.wait(timeout=timeout)
    except BaseException:
        # a timeout or an interrupt must not leave worker processes behind
        proc.terminate()
        try:
            proc.wait(timeout=_STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        raise
