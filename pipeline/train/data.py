"""Keyed, resumable data order for training: an epoch's batches as a pure function of (seed, epoch).

:class:`EpochBatchSampler` draws the epoch's permutation from a generator seeded with
``derive_seed(seed, STREAM_ORDER, epoch)``, cuts it into global batches of ``batch_size`` samples and
can start at any batch of the epoch, which is how a resumed run skips what it already trained on.
Under DDP, each global batch is dealt over the ranks by striding (``block[rank::world_size]``, the
same interleave as ``torch.utils.data.DistributedSampler``), so the union of the ranks' batches at
step k is exactly the single-process batch k: the effective batch is ``batch_size`` whatever the
number of ranks. A last, partial global batch (``drop_last=False``) is padded by wrapping to the start
of the permutation so every rank gets the same number of samples (DDP needs equal step counts).

Items are addressed as ``(epoch, index)`` pairs; :class:`KeyedDataset` reads ``dataset[index]`` and,
when an ``augment`` hook is given, calls it with a NumPy generator seeded from
``(seed, STREAM_SAMPLE, epoch, index)``. Augmentation thus does not depend on which worker process,
which rank or which run (first or resumed) produced the sample.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sized
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from pipeline.train.seeding import (
    STREAM_LOADER,
    STREAM_ORDER,
    STREAM_SAMPLE,
    derive_seed,
    make_generator,
    seed_worker,
)

Augment = Callable[[Any, np.random.Generator], Any]
ItemKey = tuple[int, int]  # (epoch, dataset index)


def batches_per_epoch(num_samples: int, batch_size: int, drop_last: bool) -> int:
    """Number of global batches (optimizer steps) in one epoch."""
    return num_samples // batch_size if drop_last else -(-num_samples // batch_size)


class EpochBatchSampler(Sampler[list[ItemKey]]):
    """This rank's share of the global batches ``start_batch..`` of one epoch, as (epoch, index) keys."""

    def __init__(
        self,
        num_samples: int,
        batch_size: int,
        seed: int,
        epoch: int,
        start_batch: int = 0,
        rank: int = 0,
        world_size: int = 1,
        shuffle: bool = True,
        drop_last: bool = False,
    ) -> None:
        if batch_size % world_size != 0:
            raise ValueError(f"batch_size {batch_size} is not divisible by the world size {world_size}")
        if num_samples <= 0 or batch_size <= 0:
            raise ValueError(f"need samples and a positive batch size, got {num_samples} and {batch_size}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside world size {world_size}")
        self.num_samples = num_samples
        self.batch_size = batch_size
        self.seed = seed
        self.epoch = epoch
        self.start_batch = start_batch
        self.rank = rank
        self.world_size = world_size
        self.shuffle = shuffle
        self.num_batches = batches_per_epoch(num_samples, batch_size, drop_last)

    def order(self) -> list[int]:
        """The epoch's global sample order (a permutation of range(num_samples) when shuffling)."""
        if not self.shuffle:
            return list(range(self.num_samples))
        gen = make_generator(derive_seed(self.seed, STREAM_ORDER, self.epoch))
        return torch.randperm(self.num_samples, generator=gen).tolist()

    def __len__(self) -> int:
        return max(self.num_batches - self.start_batch, 0)

    def __iter__(self) -> Iterator[list[ItemKey]]:
        order = self.order()
        for k in range(self.start_batch, self.num_batches):
            block = order[k * self.batch_size : (k + 1) * self.batch_size]
            short = -len(block) % self.world_size
            block = block + [order[j % len(order)] for j in range(short)]
            yield [(self.epoch, i) for i in block[self.rank :: self.world_size]]


class KeyedDataset(Dataset[Any]):
    """Wraps a map-style dataset so items are fetched by (epoch, index) and augmented reproducibly."""

    def __init__(self, dataset: Dataset[Any], seed: int, augment: Augment | None = None) -> None:
        self.dataset = dataset
        self.seed = seed
        self.augment = augment

    def __len__(self) -> int:
        if not isinstance(self.dataset, Sized):
            raise TypeError("the training dataset must define __len__")
        return len(self.dataset)

    def __getitem__(self, key: ItemKey) -> Any:
        epoch, index = key
        sample = self.dataset[index]
        if self.augment is not None:
            rng = np.random.default_rng(derive_seed(self.seed, STREAM_SAMPLE, epoch, index))
            sample = self.augment(sample, rng)
        return sample


def make_loader(
    dataset: KeyedDataset,
    sampler: EpochBatchSampler,
    num_workers: int,
    collate_fn: Callable[[list[Any]], Any] | None = None,
    pin_memory: bool = False,
) -> DataLoader[Any]:
    """A DataLoader over ``sampler``'s batches with seeded workers.

    The worker base seed comes from a generator keyed by (seed, epoch, start batch), so worker-side
    global randomness is reproducible for a fixed ``num_workers``; keyed augmentation is
    reproducible for any ``num_workers``.
    """
    gen = make_generator(derive_seed(sampler.seed, STREAM_LOADER, sampler.epoch, sampler.start_batch))
    return DataLoader(
        dataset,
        batch_sampler=sampler,
        num_workers=num_workers,
        collate_fn=collate_fn,
        pin_memory=pin_memory,
        worker_init_fn=seed_worker if num_workers > 0 else None,
        generator=gen,
    )
