"""Order-preserving parallel map with a bounded number of results in flight (streaming stages)."""

from __future__ import annotations

import multiprocessing as mp
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import TypeVar

A = TypeVar("A")
R = TypeVar("R")


def _init_worker() -> None:
    """One thread per worker process: the workers are the parallelism (no oversubscribed cores)."""
    import cv2

    cv2.setNumThreads(1)
    torch = sys.modules.get("torch")  # only if the worker's code uses it (importing it costs seconds)
    if torch is not None:
        torch.set_num_threads(1)


def ordered_map(fn: Callable[[A], R], items: Iterable[A], workers: int, in_flight: int | None = None) -> Iterator[R]:
    """Yield ``fn(item)`` for each item, in order, computed by ``workers`` processes.

    At most ``in_flight`` (default ``2 * workers``) results exist at once, so memory stays bounded by
    a few items however long ``items`` is. ``workers <= 1`` runs in this process. ``fn`` must be a
    module-level function (picklable). Exceptions from ``fn`` propagate to the caller unchanged.
    """
    if workers <= 1:
        for item in items:
            yield fn(item)
        return
    limit = in_flight or 2 * workers
    ctx = mp.get_context("spawn")  # no fork: safe with threads (torch, zarr) in the parent
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker) as pool:
        pending: deque[Future[R]] = deque()
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= limit:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
