"""The compiled sorted key index behind the sampler's ranking, against sorted-list and np.sort references."""
from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from flock_torchrl.replay._compiled import (
    FENCE_STRIDE,
    RankIndex,
    _padded_keys,
    base_ranks,
    key_priorities,
    key_slots,
    make_keys,
)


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
def test_matches_a_sorted_reference(merge_threshold: int, remember: bool) -> None:
    _random_walk(RankIndex(merge_threshold), steps=150, seed=merge_threshold, remember=remember)


def _walk(index: RankIndex, steps: int, seed: int, batch: int, remember: bool) -> None:
    """Random replacements (re-inserting removed keys, removing fresh ones) checked against np.sort."""
    rng = np.random.default_rng(seed)
    universe = 20 * batch + 100
    reference = rng.choice(universe, 4 * batch, replace=False)
    index.rebuild(torch.from_numpy(reference))
    recently_removed = np.empty(0, dtype=np.int64)
    for step in range(steps):
        expected = np.sort(reference)
        if remember and expected.size:
            looked = rng.integers(0, expected.size, batch)
            got = index.keys_at(torch.from_numpy(looked), remember=True)
            np.testing.assert_array_equal(got.numpy(), expected[looked])
            pool = expected[looked]
        else:
            pool = expected
        n_removed = min(pool.size, int(rng.integers(0, batch + 1)))
        removed = np.unique(rng.choice(pool, n_removed, replace=True)) if n_removed else pool[:0]
        reference = np.setdiff1d(reference, removed)
        absent = np.setdiff1d(np.arange(universe), reference)
        fresh = rng.choice(absent, min(absent.size, int(rng.integers(0, batch + 1))), replace=False)
        inserted = np.union1d(fresh, np.intersect1d(recently_removed, absent))  # keys back from dead
        recently_removed = removed
        reference = np.union1d(reference, inserted)
        index.replace(torch.from_numpy(removed.astype(np.int64)), torch.from_numpy(inserted.astype(np.int64)))
        expected = np.sort(reference)
        assert len(index) == expected.size, step
        assert index.pending <= index.merge_threshold, step
        if expected.size:
            positions = rng.integers(0, expected.size, 2 * batch)
            np.testing.assert_array_equal(index.keys_at(torch.from_numpy(positions)).numpy(), expected[positions])
            descending = np.sort(positions)[::-1].copy()
            np.testing.assert_array_equal(index.keys_at(torch.from_numpy(descending)).numpy(), expected[descending])
    np.testing.assert_array_equal(index.keys().numpy(), np.sort(reference))
    assert index.pending == 0


@pytest.mark.parametrize("remember", [False, True])
@pytest.mark.parametrize("merge_threshold", [1, 30, 90, 200, 1000])
def test_batched_replacements_match_np_sort(remember: bool, merge_threshold: int) -> None:
    """Batches of removals and insertions (keys coming back from dead too), merges at every step size."""
    _walk(RankIndex(merge_threshold), steps=80, seed=merge_threshold, batch=25, remember=remember)


@pytest.mark.parametrize("size", [0, 1, FENCE_STRIDE - 1, FENCE_STRIDE, FENCE_STRIDE + 1, 1000, 4096])
def test_fenced_search_is_searchsorted(size: int) -> None:
    rng = np.random.default_rng(size)
    keys = np.sort(rng.choice(10 * size + 10, size, replace=False)).astype(np.int64)
    # Queries below, between, on and above the keys, sorted as the index passes them.
    queries = np.sort(np.concatenate([rng.integers(-5, 10 * size + 20, 300), keys[::7], [-1, 10 * size + 30]]))
    padded = _padded_keys(size)
    padded[:size] = keys
    got = np.empty(queries.size, dtype=np.int64)
    base_ranks(padded, padded[FENCE_STRIDE - 1 :: FENCE_STRIDE].copy(), queries.astype(np.int64), got)
    np.testing.assert_array_equal(got, np.searchsorted(keys, queries))


@pytest.mark.parametrize("merge_threshold", [1, 50, 10**6])
def test_empty_and_refilled(merge_threshold: int) -> None:
    index = RankIndex(merge_threshold)
    assert len(index) == 0 and index.keys().tolist() == []
    index.replace(torch.empty(0, dtype=torch.int64), torch.empty(0, dtype=torch.int64))
    index.replace(torch.empty(0, dtype=torch.int64), torch.tensor([7, 3, 5]))
    assert index.keys_at(torch.tensor([2, 0, 1])).tolist() == [7, 3, 5]
    index.replace(torch.tensor([3, 5, 7]), torch.empty(0, dtype=torch.int64))
    assert len(index) == 0
    index.replace(torch.empty(0, dtype=torch.int64), torch.tensor([9, 2, 5]))  # 5 back after being removed
    assert index.keys_at(torch.tensor([0, 1, 2])).tolist() == [2, 5, 9]
    assert index.keys().tolist() == [2, 5, 9]


def test_keys_order_by_priority_then_slot() -> None:
    priority = torch.tensor([0.5, 2.0, 0.5, 0.0, 1e30])
    slots = torch.arange(5)
    keys = make_keys(priority, slots)
    assert keys.argsort().tolist() == [3, 0, 2, 1, 4]
    assert torch.equal(key_slots(keys), slots)
    assert torch.equal(key_priorities(keys), priority)
    big_slot = torch.tensor([2**32 - 1])
    assert key_slots(make_keys(torch.tensor([3.0]), big_slot)).item() == 2**32 - 1


def test_merge_threshold_bounds_the_pending_work() -> None:
    index = RankIndex(merge_threshold=100)
    index.rebuild(torch.arange(0, 10_000, 2))
    for start in range(1, 2001, 40):
        index.replace(torch.arange(start - 1, start + 39, 2), torch.arange(start, start + 40, 2))
        assert index.pending <= 100
    assert len(index) == 5000


def test_absent_key_and_bad_position_raise_and_change_nothing() -> None:
    index = RankIndex(merge_threshold=100)
    index.rebuild(torch.tensor([10, 20, 30]))
    index.replace(torch.tensor([20]), torch.tensor([25]))
    with pytest.raises(KeyError, match="cannot remove key 20"):  # removed already: a dead base key
        index.replace(torch.tensor([10, 20]), torch.tensor([5]))
    with pytest.raises(KeyError, match="cannot remove key 7"):
        index.replace(torch.tensor([7]), torch.tensor([], dtype=torch.int64))
    with pytest.raises(KeyError, match="cannot remove key 10"):
        index.replace(torch.tensor([10, 10]), torch.tensor([], dtype=torch.int64))
    assert index.keys_at(torch.arange(3)).tolist() == [10, 25, 30]
    with pytest.raises(IndexError, match="position 3 is out of range for 3 keys"):
        index.keys_at(torch.tensor([0, 3]))
    with pytest.raises(IndexError, match="position -1"):
        index.keys_at(torch.tensor([-1]))


def test_bad_threshold_raises() -> None:
    with pytest.raises(ValueError, match="merge_threshold=0"):
        RankIndex(0)
