"""Keyed data order: permutations per epoch, resumable start, DDP sharding, keyed augmentation."""

from __future__ import annotations

import pytest
import torch
from train_toy_job import ToyRegression, jitter

from pipeline.train import EpochBatchSampler, KeyedDataset
from pipeline.train.data import batches_per_epoch, make_loader


def _flat(batches: list[list[tuple[int, int]]]) -> list[int]:
    return [i for b in batches for _, i in b]


def test_each_epoch_is_a_seeded_permutation() -> None:
    e0 = list(EpochBatchSampler(10, 3, seed=4, epoch=0))
    assert sorted(_flat(e0)) == list(range(10))
    assert [len(b) for b in e0] == [3, 3, 3, 1]
    assert all(ep == 0 for b in e0 for ep, _ in b)
    assert list(EpochBatchSampler(10, 3, seed=4, epoch=0)) == e0
    assert _flat(list(EpochBatchSampler(10, 3, seed=4, epoch=1))) != _flat(e0)
    assert _flat(list(EpochBatchSampler(10, 3, seed=5, epoch=0))) != _flat(e0)


def test_no_shuffle_keeps_dataset_order_and_drop_last_drops_the_tail() -> None:
    batches = list(EpochBatchSampler(7, 3, seed=0, epoch=0, shuffle=False, drop_last=True))
    assert [[i for _, i in b] for b in batches] == [[0, 1, 2], [3, 4, 5]]
    assert batches_per_epoch(7, 3, drop_last=True) == 2
    assert batches_per_epoch(7, 3, drop_last=False) == 3


def test_start_batch_yields_the_rest_of_the_same_epoch() -> None:
    full = list(EpochBatchSampler(11, 2, seed=1, epoch=3))
    rest = EpochBatchSampler(11, 2, seed=1, epoch=3, start_batch=4)
    assert len(rest) == len(full) - 4
    assert list(rest) == full[4:]


@pytest.mark.parametrize(("n", "batch", "world"), [(12, 4, 2), (10, 4, 2), (9, 6, 3), (5, 4, 4)])
def test_ranks_share_each_global_batch(n: int, batch: int, world: int) -> None:
    single = list(EpochBatchSampler(n, batch, seed=2, epoch=1))
    per_rank = [list(EpochBatchSampler(n, batch, 2, 1, rank=r, world_size=world)) for r in range(world)]
    assert all(len(p) == len(single) for p in per_rank)  # DDP needs equal step counts
    for k, global_batch in enumerate(single):
        shares = [p[k] for p in per_rank]
        assert len({len(s) for s in shares}) == 1  # equal per-rank batch sizes
        union = {i for s in shares for _, i in s}
        wanted = {i for _, i in global_batch}
        if len(global_batch) % world == 0:
            assert union == wanted and sum(len(s) for s in shares) == len(global_batch)
        else:  # a short tail is padded by wrapping around the permutation
            assert union >= wanted


def test_sampler_rejects_batch_not_divisible_by_world_size() -> None:
    with pytest.raises(ValueError, match="not divisible"):
        EpochBatchSampler(10, 3, seed=0, epoch=0, rank=0, world_size=2)
    with pytest.raises(ValueError, match="positive batch"):
        EpochBatchSampler(0, 3, seed=0, epoch=0)


def test_keyed_augmentation_depends_only_on_epoch_and_index() -> None:
    data = KeyedDataset(ToyRegression(6), seed=3, augment=jitter)
    a = data[(2, 4)][0]
    data[(0, 1)]
    assert torch.equal(data[(2, 4)][0], a)
    assert not torch.equal(data[(3, 4)][0], a)
    assert not torch.equal(data[(2, 5)][0], ToyRegression(6)[5][0])
    assert torch.equal(KeyedDataset(ToyRegression(6), seed=3)[(2, 4)][0], ToyRegression(6)[4][0])


@pytest.mark.integration
def test_workers_produce_the_same_batches_as_the_main_process() -> None:
    data = KeyedDataset(ToyRegression(10), seed=8, augment=jitter)

    def batches(workers: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return list(make_loader(data, EpochBatchSampler(10, 4, seed=8, epoch=1), num_workers=workers))

    main, workers = batches(0), batches(2)
    assert len(main) == len(workers) == 3
    for (xa, ya), (xb, yb) in zip(main, workers, strict=True):
        assert torch.equal(xa, xb) and torch.equal(ya, yb)
