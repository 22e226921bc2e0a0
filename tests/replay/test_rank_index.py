"""The incremental sorted key index behind the sampler's ranking, against a sorted-list reference.

Every contract test runs on both implementations: the NumPy/torch ``RankIndex`` and the compiled
CPU ``CompiledRankIndex`` (the one the sampler uses on CPU).
"""
from __future__ import annotations

import random

import pytest
import torch

import flock_torchrl.replay._backend as backend
import flock_torchrl.replay.rank_index as rank_index
from flock_torchrl.replay.compiled_index import CompiledRankIndex
from flock_torchrl.replay.rank_index import RankIndex, key_priorities, key_slots, make_keys

INDEXES = {"numpy": RankIndex, "compiled": CompiledRankIndex}


@pytest.fixture(params=sorted(INDEXES))
def index_class(request: pytest.FixtureRequest) -> type:
    return INDEXES[request.param]


def _random_walk(index: RankIndex, steps: int, seed: int, remember: bool) -> None:
    rng = random.Random(seed)
    gen = torch.Generator().manual_seed(seed)
    reference = set(rng.sample(range(10**6), 300))
    index.rebuild(torch.tensor(sorted(reference)[::-1]))
    for step in range(steps):
        present = sorted(reference)
        if remember and present:  # look some keys up first, then remove (some of) them
            looked = torch.randint(0, len(present), (40,), generator=gen)
            index.keys_at(looked, remember=True)
            pool = [present[i] for i in looked.tolist()] + rng.sample(present, min(5, len(present)))
            removed = sorted(set(rng.sample(pool, min(len(set(pool)), rng.randint(0, 30)))))
        else:
            removed = rng.sample(present, min(len(present), rng.randint(0, 30)))
        reference -= set(removed)
        candidates = list(set(rng.sample(range(10**6), 40)) - reference) + removed[:3]  # re-insert some
        inserted = rng.sample(candidates, rng.randint(0, min(30, len(candidates))))
        reference |= set(inserted)
        index.replace(torch.tensor(removed, dtype=torch.int64), torch.tensor(inserted, dtype=torch.int64))
        expected = sorted(reference)
        assert len(index) == len(expected), step
        if expected:
            positions = torch.randint(0, len(expected), (64,), generator=gen)
            got = index.keys_at(positions)
            assert got.tolist() == [expected[p] for p in positions.tolist()], step
    assert index.keys().tolist() == sorted(reference)
    assert index.pending == 0


@pytest.mark.parametrize("merge_threshold", [1, 7, 64, 10**6])
@pytest.mark.parametrize("remember", [False, True])
def test_matches_a_sorted_reference(index_class: type, merge_threshold: int, remember: bool) -> None:
    _random_walk(index_class(merge_threshold), steps=150, seed=merge_threshold, remember=remember)


def test_torch_code_path_matches_too(monkeypatch: pytest.MonkeyPatch) -> None:
    """The non-CPU branch (pure torch) gives the same answers, exercised here on CPU tensors."""
    monkeypatch.setattr(rank_index, "array_ops", backend._TorchOps)
    _random_walk(RankIndex(50), steps=100, seed=3, remember=True)


def test_remove_everything_then_refill(index_class: type) -> None:
    index = index_class(merge_threshold=10**6)
    index.rebuild(torch.tensor([5, 1, 3]))
    index.replace(torch.tensor([1, 3, 5]), torch.tensor([]).long())
    assert len(index) == 0
    index.replace(torch.tensor([]).long(), torch.tensor([9, 2]))
    assert index.keys_at(torch.tensor([0, 1])).tolist() == [2, 9]
    assert index.keys().tolist() == [2, 9]


def test_keys_order_by_priority_then_slot() -> None:
    priority = torch.tensor([0.5, 2.0, 0.5, 0.0, 1e30])
    slots = torch.arange(5)
    keys = make_keys(priority, slots)
    assert keys.argsort().tolist() == [3, 0, 2, 1, 4]
    assert torch.equal(key_slots(keys), slots)
    assert torch.equal(key_priorities(keys), priority)
    big_slot = torch.tensor([2**32 - 1])
    assert key_slots(make_keys(torch.tensor([3.0]), big_slot)).item() == 2**32 - 1


def test_merge_threshold_bounds_the_pending_work(index_class: type) -> None:
    index = index_class(merge_threshold=100)
    index.rebuild(torch.arange(0, 10_000, 2))
    for start in range(1, 2001, 40):
        index.replace(torch.arange(start - 1, start + 39, 2), torch.arange(start, start + 40, 2))
        assert index.pending <= 100
    assert len(index) == 5000


def test_bad_threshold_raises(index_class: type) -> None:
    with pytest.raises(ValueError, match="merge_threshold=0"):
        index_class(0)
