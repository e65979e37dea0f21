"""Seeding: keyed seeds, global seeding of every generator, worker seeding, deterministic-mode restore."""

from __future__ import annotations

import random
import sys

import numpy as np
import pytest
import torch

from pipeline.train import derive_seed, deterministic_mode, make_generator, seed_everything, seed_worker


def _draws() -> tuple[float, float, float]:
    return random.random(), float(np.random.rand()), float(torch.rand(()))


def test_derive_seed_is_a_pure_function_of_its_keys() -> None:
    assert derive_seed(5, 1, 2) == derive_seed(5, 1, 2)
    seeds = {derive_seed(5), derive_seed(6), derive_seed(5, 1), derive_seed(5, 1, 2), derive_seed(5, 2, 1)}
    assert len(seeds) == 5  # key order and key count matter
    assert all(0 <= s < 2**63 for s in seeds)


def test_derive_seed_rejects_negative_keys() -> None:
    with pytest.raises(ValueError, match="non-negative"):
        derive_seed(1, -1)
    with pytest.raises(ValueError, match="non-negative"):
        seed_everything(-3)


def test_seed_everything_reseeds_python_numpy_and_torch() -> None:
    seed_everything(123)
    first = _draws()
    _draws()
    seed_everything(123)
    assert _draws() == first
    seed_everything(124)
    assert _draws() != first


def test_seed_everything_accepts_seeds_beyond_32_bits() -> None:
    seed_everything(derive_seed(1, 2))  # numpy's legacy generator only takes 32-bit seeds
    a = _draws()
    seed_everything(derive_seed(1, 2))
    assert _draws() == a


def test_make_generator_is_independent_of_global_state() -> None:
    a = torch.rand(4, generator=make_generator(9))
    torch.manual_seed(0)
    torch.rand(10)
    assert torch.equal(torch.rand(4, generator=make_generator(9)), a)


def test_seed_worker_seeds_numpy_and_random_from_torch_initial_seed() -> None:
    torch.manual_seed(2**40 + 17)  # what the DataLoader does in a worker: base_seed + worker_id
    seed_worker(0)
    got = (float(np.random.rand()), random.random())
    np.random.seed((2**40 + 17) % 2**32)
    random.seed((2**40 + 17) % 2**32)
    assert got == (float(np.random.rand()), random.random())


def test_deterministic_mode_sets_and_restores_torch_flags() -> None:
    before = (torch.are_deterministic_algorithms_enabled(), torch.backends.cudnn.benchmark)
    with deterministic_mode(warn_only=True):
        assert torch.are_deterministic_algorithms_enabled()
        assert torch.is_deterministic_algorithms_warn_only_enabled()
        assert torch.backends.cudnn.deterministic and not torch.backends.cudnn.benchmark
    assert (torch.are_deterministic_algorithms_enabled(), torch.backends.cudnn.benchmark) == before


def test_deterministic_mode_restores_flags_after_an_error() -> None:
    before = torch.are_deterministic_algorithms_enabled()
    with pytest.raises(RuntimeError, match="boom"), deterministic_mode():
        raise RuntimeError("boom")
    assert torch.are_deterministic_algorithms_enabled() == before


def test_deterministic_mode_disabled_changes_nothing() -> None:
    before = torch.are_deterministic_algorithms_enabled()
    with deterministic_mode(enabled=False):
        assert torch.are_deterministic_algorithms_enabled() == before


@pytest.mark.parametrize("inductor_loaded", [False, True])
def test_deterministic_mode_sets_the_same_flags_with_or_without_inductor(
    inductor_loaded: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without torch._inductor loaded, the flags are set on torch's core and inductor stays unloaded (its
    import costs a training process 1-2 s); with it loaded, the public function sets inductor's flag too."""
    if inductor_loaded:
        import torch._inductor.config as inductor_config

        monkeypatch.setattr(inductor_config, "deterministic", False)
    else:
        monkeypatch.delitem(sys.modules, "torch._inductor.config", raising=False)
    before = torch.are_deterministic_algorithms_enabled()
    with deterministic_mode(warn_only=False):
        assert torch.are_deterministic_algorithms_enabled()
        assert not torch.is_deterministic_algorithms_warn_only_enabled()
        assert ("torch._inductor.config" in sys.modules) is inductor_loaded
        if inductor_loaded:
            assert sys.modules["torch._inductor.config"].deterministic is True
    assert torch.are_deterministic_algorithms_enabled() == before
