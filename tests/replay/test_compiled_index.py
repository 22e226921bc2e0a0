"""The compiled CPU rank index against the NumPy one: the same keys after every operation, clear
errors for keys and positions that are not there, and the sampler built on it unchanged."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import flock_torchrl.replay.compiled_index as compiled_index
from flock_torchrl.replay import RankBasedSampler
from flock_torchrl.replay.compiled_index import CompiledRankIndex, make_rank_index
from flock_torchrl.replay.rank_index import RankIndex


def _replace_both(indexes: list, removed: np.ndarray, inserted: np.ndarray) -> None:
    for index in indexes:
        index.replace(torch.from_numpy(removed), torch.from_numpy(inserted))


@pytest.mark.parametrize("merge_threshold", [1, 5, 50, 400])
def test_every_lookup_equals_the_numpy_index(merge_threshold: int) -> None:
    """Long random walks (sampled keys removed, removed keys re-inserted): same keys at every step."""
    rng = np.random.default_rng(merge_threshold)
    live = set(rng.choice(10**6, 300, replace=False).tolist())
    numpy_index, compiled = RankIndex(merge_threshold), CompiledRankIndex(merge_threshold)
    for index in (numpy_index, compiled):
        index.rebuild(torch.tensor(list(live)))
    for step in range(200):
        positions = torch.from_numpy(rng.integers(0, len(live), int(rng.integers(1, 40))))
        remember = bool(rng.integers(2))
        looked = compiled.keys_at(positions, remember)
        assert torch.equal(looked, numpy_index.keys_at(positions, remember)), step
        if rng.integers(2):
            removed = np.unique(looked.numpy())
        else:
            removed = rng.choice(sorted(live), min(len(live), int(rng.integers(0, 30))), replace=False)
        kept = live - set(removed.tolist())
        fresh = set(rng.integers(0, 10**6, int(rng.integers(0, 40))).tolist()) - kept
        if len(removed) and rng.integers(3) == 0:
            fresh.add(int(removed[0]))  # a key removed and inserted again in one call
        live = kept | fresh
        _replace_both([numpy_index, compiled], removed.astype(np.int64), np.array(sorted(fresh), dtype=np.int64))
        assert len(compiled) == len(numpy_index) == len(live) and compiled.pending == numpy_index.pending
    assert compiled.keys().tolist() == numpy_index.keys().tolist() == sorted(live)


def test_absent_key_and_bad_position_raise_and_change_nothing() -> None:
    index = CompiledRankIndex(merge_threshold=100)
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


def test_make_rank_index_falls_back_without_numba(monkeypatch: pytest.MonkeyPatch) -> None:
    assert isinstance(make_rank_index(64), CompiledRankIndex)
    monkeypatch.setattr(compiled_index, "kernels", None)
    assert type(make_rank_index(64)) is RankIndex


def _training_pattern(sampler: RankBasedSampler, steps: int, seed: int) -> list[torch.Tensor]:
    """Fill, then sample per agent and write back per-agent priorities with repeats and skips."""
    from torchrl.data import LazyTensorStorage
    from tensordict import TensorDict

    storage = LazyTensorStorage(2000)
    storage.set(torch.arange(2000), TensorDict({"x": torch.zeros(2000)}, [2000]))
    gen = torch.Generator().manual_seed(seed)
    sampler.mark_update(torch.arange(1500))
    sampler.update_priority(torch.arange(1500), torch.rand(1500, generator=gen, dtype=torch.float64))
    out = []
    for step in range(steps):
        index, info = sampler.sample_per_agent(storage, 128, 3)
        out += [index, info["priority_weight"]]
        priority = torch.rand(3, 128, generator=gen)
        index = index.clone()
        index[0, :4] = index[1, :4]  # repeated slots: the last row's value wins
        index[2, -3:] = -1  # rows a MaxValueWriter did not write
        sampler.update_priority(index, priority)
        sampler.mark_update(torch.arange(1500 + step, 1501 + step))  # a new transition
    out += [sampler.ranks(), sampler._priority.clone()]
    return out


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sampler_samples_and_ranks_as_with_the_numpy_index(
    monkeypatch: pytest.MonkeyPatch, dtype: torch.dtype
) -> None:
    def run() -> list[torch.Tensor]:
        sampler = RankBasedSampler(2000, alpha=0.7, beta=0.5, dtype=dtype, merge_threshold=300)
        torch.manual_seed(0)
        return _training_pattern(sampler, steps=25, seed=3)

    compiled = run()
    monkeypatch.setattr(compiled_index, "kernels", None)
    reference = run()
    assert len(compiled) == len(reference)
    for got, expected in zip(compiled, reference):
        assert torch.equal(got, expected)


def test_sampler_errors_name_the_bad_value_and_keep_the_state() -> None:
    sampler = RankBasedSampler(100)
    sampler.update_priority(torch.arange(10), torch.rand(10))
    before = sampler.state_dict()
    with pytest.raises(ValueError, match=r"index out of range \[0, 100\): got index 100"):
        sampler.update_priority(torch.tensor([3, 100]), torch.tensor([1.0, 2.0]))
    with pytest.raises(ValueError, match="priority must be finite, got priority=nan"):
        sampler.update_priority(torch.tensor([3, 4]), torch.tensor([1.0, float("nan")]))
    after = sampler.state_dict()
    for key, value in before.items():
        assert torch.equal(value, after[key]) if isinstance(value, torch.Tensor) else value == after[key]
