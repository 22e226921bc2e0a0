"""A priority update reaches the very next sample (the default), and per-agent sampling and updates."""
from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch
import yaml
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from flock_torchrl.replay import RankBasedSampler, make_rank_based_buffer, sample_per_agent

CONF = Path(__file__).resolve().parents[2] / "conf" / "replay" / "rank.yaml"


def _rank_law(size: int, alpha: float) -> torch.Tensor:
    """P(rank r) = r^-α / Σ_j j^-α for r = 1..size, written out here (float64)."""
    weights = torch.tensor([r ** -alpha for r in range(1, size + 1)], dtype=torch.float64)
    return weights / weights.sum()


def _filled_buffer(size: int, seed: int = 0, **kwargs) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(size), sampler=RankBasedSampler(size, **kwargs), batch_size=1024,
        generator=torch.Generator().manual_seed(seed),
    )
    rb.extend(TensorDict({"obs": torch.arange(size, dtype=torch.float32)}, [size]))
    return rb


def _frequency(rb: TensorDictReplayBuffer, slot: int, batches: int) -> float:
    hits = sum(int((rb.sample()["index"] == slot).sum()) for _ in range(batches))
    return hits / (batches * rb.batch_size)


def test_an_update_shows_at_the_next_sample_by_default() -> None:
    """The setting of TorchRL's anchor-index test: 20 equal slots, one boosted to 1000."""
    size, alpha = 20, 1.0
    rb = _filled_buffer(size, alpha=alpha, beta=1.0)
    rb.update_priority(torch.arange(size), torch.ones(size))
    boosted = int(rb.sample()["index"][0])
    rb.update_priority(torch.tensor([boosted]), torch.tensor([1000.0]))
    assert rb.sampler.ranks()[0].item() == boosted
    top = _rank_law(size, alpha)[0].item()  # 1 / H_20 ≈ 0.278
    first = rb.sample()["index"]  # the very next batch already follows the update
    assert abs((first == boosted).float().mean().item() - top) < 0.05
    assert _frequency(rb, boosted, 200) == pytest.approx(top, abs=0.005)  # sd ≈ 0.001


def test_a_demoted_slot_drops_at_the_next_sample() -> None:
    size, alpha = 50, 0.7
    rb = _filled_buffer(size, alpha=alpha)
    rb.update_priority(torch.arange(size), torch.linspace(1.0, 2.0, size))  # slot 49 on top
    rb.update_priority(torch.tensor([size - 1]), torch.tensor([0.0]))  # now the lowest
    assert _frequency(rb, size - 1, 200) == pytest.approx(_rank_law(size, alpha)[-1].item(), abs=0.002)


def test_lagged_mode_keeps_the_old_rank_until_the_rerank() -> None:
    size, alpha = 20, 1.0
    rb = _filled_buffer(size, alpha=alpha, rerank_every=100)
    rb.update_priority(torch.arange(size), torch.linspace(1.0, 2.0, size))
    rb.sampler.rerank()
    rb.update_priority(torch.tensor([0]), torch.tensor([1000.0]))  # slot 0: lowest rank -> top
    law = _rank_law(size, alpha)
    assert _frequency(rb, 0, 50) == pytest.approx(law[-1].item(), abs=0.01)
    for _ in range(99):  # the 100th update call folds the boost in
        rb.update_priority(torch.tensor([5]), torch.tensor([1.5]))
    assert _frequency(rb, 0, 50) == pytest.approx(law[0].item(), abs=0.02)


def test_training_config_keeps_the_lagged_recipe_explicitly() -> None:
    sampler = yaml.safe_load(CONF.read_text())["sampler"]
    assert sampler["rerank_every"] == 100 and "exact" not in sampler
    assert RankBasedSampler(10).rerank_every == 1 and RankBasedSampler(10).exact


def test_exact_argument_is_deprecated_but_old_configs_still_build() -> None:
    with pytest.warns(DeprecationWarning, match="rerank_every"):
        assert RankBasedSampler(10, rerank_every=100, exact=False).rerank_every == 100
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="rerank_every=5"):
        RankBasedSampler(10, rerank_every=5, exact=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        RankBasedSampler(10, rerank_every=7)


def test_loading_a_lagged_state_into_an_exact_sampler_ranks_the_pending_updates() -> None:
    lagged = RankBasedSampler(30, rerank_every=50)
    lagged.update_priority(torch.arange(30), torch.linspace(1.0, 2.0, 30))
    lagged.rerank()
    lagged.update_priority(torch.tensor([0]), torch.tensor([9.0]))  # pending
    exact = RankBasedSampler(30)
    exact.load_state_dict(lagged.state_dict())
    assert exact.ranks()[0].item() == 0 and lagged.ranks()[0].item() == 29


# ---------------------------------------------------------------- N per-agent batches
def _storage(size: int) -> LazyTensorStorage:
    storage = LazyTensorStorage(size)
    storage.set(torch.arange(size), TensorDict({"obs": torch.arange(size)}, [size]))
    return storage


def _ranked(size: int, seed: int, **kwargs) -> RankBasedSampler:
    sampler = RankBasedSampler(size, **kwargs)
    sampler.update_priority(torch.arange(size), torch.rand(size, generator=torch.Generator().manual_seed(seed)))
    return sampler


def test_per_agent_batches_equal_consecutive_samples_without_updates() -> None:
    storage = _storage(500)
    one_call, sequential = _ranked(500, 1), _ranked(500, 1)
    one_call._rng, sequential._rng = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    index, info = one_call.sample_per_agent(storage, 256, 3)
    assert index.shape == info["priority_weight"].shape == (3, 256)
    for agent in range(3):
        expected_index, expected_info = sequential.sample(storage, 256)
        assert torch.equal(index[agent], expected_index)
        assert torch.equal(info["priority_weight"][agent], expected_info["priority_weight"])
        assert info["priority_weight"][agent].max() == 1.0  # each batch normalized on its own


@pytest.mark.parametrize("per_agent_columns", [False, True])
def test_one_call_update_equals_sequential_updates_in_agent_order(per_agent_columns: bool) -> None:
    size, n_agents, batch = 400, 3, 300
    storage = _storage(size)
    one_call, sequential = _ranked(size, 2, merge_threshold=500), _ranked(size, 2, merge_threshold=500)
    gen = torch.Generator().manual_seed(4)
    for _ in range(4):
        index, _ = one_call.sample_per_agent(storage, batch, n_agents)
        index[2, :50] = index[0, :50]  # the same slots for agents 0 and 2: agent 2's value must win
        shape = (n_agents, batch, 3) if per_agent_columns else (n_agents, batch)
        priority = torch.rand(shape, generator=gen) * 10
        one_call.update_priority(index, priority)
        for agent in range(n_agents):
            sequential.update_priority(index[agent], priority[agent])
        assert torch.equal(one_call._priority, sequential._priority)
        assert torch.equal(one_call.ranks(), sequential.ranks())
        assert one_call.default_priority == sequential.default_priority
    values = priority.amax(-1) if per_agent_columns else priority
    last = {}  # slot -> its value in the last (agent, position) that names it
    for slot, value in zip(index.reshape(-1).tolist(), values.reshape(-1).tolist()):
        last[slot] = value
    slots = torch.tensor(sorted(last))
    expected = torch.tensor([last[s] for s in slots.tolist()]) + one_call.eps
    torch.testing.assert_close(one_call._priority[slots], expected)


def test_buffer_helper_returns_the_batches_as_one_tensordict() -> None:
    rb = make_rank_based_buffer(200, batch_size=64)
    rb.extend(TensorDict({"obs": torch.arange(150) * 10}, [150]))
    batch = sample_per_agent(rb, 3)
    assert batch.batch_size == (3, 64) and batch["priority_weight"].shape == (3, 64)
    assert torch.equal(batch["obs"], batch["index"] * 10)
    rb.update_priority(batch["index"], torch.rand(3, 64))
    with pytest.raises(ValueError, match="n_agents=0"):
        rb.sampler.sample_per_agent(rb.storage, 8, 0)
