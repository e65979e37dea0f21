"""Seeding and deterministic settings for reproducible training.

Every random stream of a training run is *keyed*: it is seeded from the run's seed plus a few
integers that say where it is used (the epoch for the data order, the epoch and sample index for an
augmentation, the step and rank for dropout, the epoch for validation). A stream therefore depends
only on where it is, not on what ran before it, which is what makes a resumed run, a run with a
different number of data workers, and (for the data) a run on a different number of ranks
reproduce an uninterrupted one.

- :func:`seed_everything` seeds Python's ``random``, NumPy's legacy global generator and torch
  (CPU and every CUDA device).
- :func:`derive_seed` mixes a seed and integer keys into a well-spread 63-bit seed
  (``numpy.random.SeedSequence``), so neighbouring keys give unrelated streams.
- :func:`seed_worker` is a ``DataLoader`` ``worker_init_fn``: torch already seeds each worker's torch
  and ``random`` generators from the loader's generator; this also seeds NumPy's global generator.
- :func:`deterministic_mode` is a context manager for deterministic kernels (see its docstring).
"""

from __future__ import annotations

import os
import random
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch

# Stream identifiers: the first key after the seed, so that e.g. the data order of epoch 3 and the
# dropout of step 3 never share a seed.
STREAM_ORDER = 1
STREAM_SAMPLE = 2
STREAM_STEP = 3
STREAM_LOADER = 4
STREAM_VAL = 5

_MAX_SEED = 2**63 - 1


def derive_seed(seed: int, *keys: int) -> int:
    """A seed in [0, 2**63) mixed from ``seed`` and non-negative integer ``keys``.

    Deterministic across processes and platforms (NumPy's ``SeedSequence`` hashing).
    """
    if seed < 0 or any(k < 0 for k in keys):
        raise ValueError(f"seeds and seed keys must be non-negative, got seed={seed}, keys={keys}")
    state = np.random.SeedSequence([seed, *keys]).generate_state(2, np.uint64)
    return int(state[0]) & _MAX_SEED


def seed_everything(seed: int) -> None:
    """Seed Python ``random``, NumPy's global generator and torch (CPU and all CUDA devices).

    NumPy's legacy generator takes 32-bit seeds, so it gets ``seed mod 2**32``.
    """
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)  # also seeds every CUDA device (lazily when CUDA is not initialised)


def make_generator(seed: int) -> torch.Generator:
    """A CPU ``torch.Generator`` seeded with ``seed``."""
    gen = torch.Generator()
    gen.manual_seed(seed)
    return gen


def seed_worker(worker_id: int) -> None:
    """``DataLoader`` ``worker_init_fn``: seed NumPy and ``random`` from the worker's torch seed.

    torch seeds each worker with ``base_seed + worker_id``, ``base_seed`` drawn from the loader's
    ``generator``; a seeded generator thus makes worker randomness reproducible for a fixed number of
    workers. (Augmentations that must also survive a resume use the keyed per-sample generator that
    :func:`pipeline.train.fit` hands them instead of global state.)
    """
    del worker_id  # already folded into torch.initial_seed() by the DataLoader
    worker_seed = torch.initial_seed() % 2**32
    np.random.seed(worker_seed)
    random.seed(worker_seed)


def _use_deterministic_algorithms(mode: bool, warn_only: bool) -> None:
    """``torch.use_deterministic_algorithms(mode, warn_only=warn_only)``, without its import of
    ``torch._inductor`` (1-2 s of every training process's start) when nothing has loaded it: that import
    only sets inductor's own flag, which ``torch.compile`` alone reads, and this project compiles nothing.
    Where inductor is loaded, the public function sets both."""
    if "torch._inductor.config" in sys.modules:
        torch.use_deterministic_algorithms(mode, warn_only=warn_only)
    else:
        torch._C._set_deterministic_algorithms(mode, warn_only=warn_only)


@contextmanager
def deterministic_mode(enabled: bool = True, warn_only: bool = True, cuda: bool = False) -> Iterator[None]:
    """Select deterministic kernels inside the block, restoring the previous settings after it.

    ``torch.use_deterministic_algorithms(True, warn_only=warn_only)`` makes torch pick deterministic
    implementations where they exist. ``warn_only=True`` (the default) turns the ops that only have a
    nondeterministic implementation into a warning instead of an error: on CPU nearly every op is
    deterministic already, while on CUDA some ops a stereo network needs (e.g. the backward of
    ``grid_sample``) have no deterministic kernel and would otherwise stop training. Pass
    ``warn_only=False`` to make such ops an error. cuDNN is set to deterministic, non-benchmarking.
    With ``cuda=True``, ``CUBLAS_WORKSPACE_CONFIG`` is set (if unset) to ``:4096:8`` as cuBLAS needs
    for deterministic results; it is a process environment variable and stays set.
    """
    if not enabled:
        yield
        return
    previous = (
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
        torch.backends.cudnn.deterministic,
        torch.backends.cudnn.benchmark,
    )
    if cuda:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    _use_deterministic_algorithms(True, warn_only)
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False
    try:
        yield
    finally:
        _use_deterministic_algorithms(previous[0], previous[1])
        torch.backends.cudnn.deterministic = previous[2]
        torch.backends.cudnn.benchmark = previous[3]
