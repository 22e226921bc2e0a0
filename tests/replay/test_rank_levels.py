"""The rank index's fenced base search and stacked patch levels, against brute-force references."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import flock_torchrl.replay._backend as backend
import flock_torchrl.replay.rank_index as rank_index
from flock_torchrl.replay._backend import FENCE_STRIDE
from flock_torchrl.replay.rank_index import RankIndex

_BACKENDS = {"numpy": backend._NumpyOps, "torch": backend._TorchOps}


def _as_numpy(values) -> np.ndarray:
    return values.numpy() if isinstance(values, torch.Tensor) else np.asarray(values)


@pytest.mark.parametrize("backend_name", sorted(_BACKENDS))
@pytest.mark.parametrize("size", [0, 1, FENCE_STRIDE - 1, FENCE_STRIDE, FENCE_STRIDE + 1, 1000, 4096])
def test_fenced_search_is_searchsorted(backend_name: str, size: int) -> None:
    ops = _BACKENDS[backend_name](torch.device("cpu"))
    rng = np.random.default_rng(size)
    keys = np.sort(rng.choice(10 * size + 10, size, replace=False)).astype(np.int64)
    # Queries below, between, on and above the keys, sorted as the index passes them.
    queries = np.sort(np.concatenate([rng.integers(-5, 10 * size + 20, 300), keys[::7], [-1, 10 * size + 30]]))
    fenced = ops.fenced(ops.array(torch.from_numpy(keys)))
    got = _as_numpy(ops.search_fenced(fenced, ops.array(torch.from_numpy(queries))))
    np.testing.assert_array_equal(got, np.searchsorted(keys, queries))


@pytest.mark.parametrize("backend_name", sorted(_BACKENDS))
def test_count_at_most_counts(backend_name: str) -> None:
    ops = _BACKENDS[backend_name](torch.device("cpu"))
    rng = np.random.default_rng(0)
    for n in (0, 1, 5, 50):
        indices = np.sort(rng.integers(0, n + 1, 40))
        got = _as_numpy(ops.count_at_most(ops.array(torch.from_numpy(indices)), n))
        np.testing.assert_array_equal(got, [(indices <= i).sum() for i in range(n)])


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


@pytest.mark.parametrize("backend_name", sorted(_BACKENDS))
@pytest.mark.parametrize("remember", [False, True])
@pytest.mark.parametrize(("merge_threshold", "top_threshold"), [(200, 40), (90, 30), (1000, 1), (60, 60)])
def test_two_patch_levels_match_np_sort(
    monkeypatch: pytest.MonkeyPatch, backend_name: str, remember: bool, merge_threshold: int, top_threshold: int
) -> None:
    """Merges of the top patch into the lower one and of both into the base, at every step size."""
    monkeypatch.setattr(rank_index, "array_ops", _BACKENDS[backend_name])
    index = RankIndex(merge_threshold, top_threshold=top_threshold)
    _walk(index, steps=80, seed=merge_threshold + top_threshold, batch=25, remember=remember)


@pytest.mark.parametrize("top_threshold", [None, 5])
def test_empty_and_refilled(top_threshold: int | None) -> None:
    index = RankIndex(merge_threshold=50, top_threshold=top_threshold)
    assert len(index) == 0
    index.replace(torch.empty(0, dtype=torch.int64), torch.empty(0, dtype=torch.int64))
    assert len(index) == 0 and index.keys().tolist() == []
    index.replace(torch.empty(0, dtype=torch.int64), torch.tensor([7, 3, 5]))
    assert index.keys_at(torch.tensor([2, 0, 1])).tolist() == [7, 3, 5]
    index.replace(torch.tensor([3, 5, 7]), torch.empty(0, dtype=torch.int64))
    assert len(index) == 0
    index.replace(torch.empty(0, dtype=torch.int64), torch.tensor([5]))  # back after being removed
    assert index.keys().tolist() == [5]


def test_removal_of_keys_from_every_level() -> None:
    """A key inserted into the top, one merged into the lower patch and one of the base, removed together."""
    index = RankIndex(merge_threshold=100, top_threshold=2)
    index.rebuild(torch.tensor([10, 20, 30, 40]))
    index.replace(torch.tensor([20]), torch.tensor([25, 35]))  # 3 pending > 2: merged into the lower patch
    assert index._top.own_pending == 0 and index.pending == 3
    index.replace(torch.empty(0, dtype=torch.int64), torch.tensor([5]))  # stays in the top patch
    index.replace(torch.tensor([5, 25, 40]), torch.tensor([20]))
    assert index.keys_at(torch.arange(len(index))).tolist() == [10, 20, 30, 35]
    assert index.keys().tolist() == [10, 20, 30, 35]


def test_bad_top_threshold_raises() -> None:
    with pytest.raises(ValueError, match="top_threshold=0"):
        RankIndex(10, top_threshold=0)
