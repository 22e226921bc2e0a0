"""RankBasedSampler as a TorchRL Sampler: law, weights, priorities, buffer paths, persistence."""
from __future__ import annotations

import io
from pathlib import Path

import pytest
import torch
from _replay_stats import chi2_critical, chi2_statistic
from tensordict import TensorDict
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    ReplayBuffer,
    TensorDictReplayBuffer,
)
from torchrl.data.replay_buffers.samplers import PrioritizedSampler
from torchrl.data.replay_buffers.scheduler import LinearScheduler

from flock_torchrl.replay import RankBasedSampler, make_rank_based_buffer


def _transitions(n: int, n_agents: int = 3, seed: int = 0) -> TensorDict:
    """Joint 3-robot transitions shaped like the flocking env's."""
    gen = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "agents": {
                "observation": torch.randn(n, n_agents, 18, generator=gen),
                "action": torch.rand(n, n_agents, 2, generator=gen),
            },
            "next": {
                "agents": {
                    "observation": torch.randn(n, n_agents, 18, generator=gen),
                    "reward": torch.randn(n, n_agents, 1, generator=gen),
                },
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
            },
            "marker": torch.arange(n),
        },
        [n],
    )


def _buffer(capacity: int, *, batch_size: int | None = None, storage=None, **kwargs) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(
        storage=storage if storage is not None else LazyTensorStorage(capacity),
        sampler=RankBasedSampler(capacity, **kwargs),
        priority_key="td_error",
        batch_size=batch_size,
    )


def _filled(capacity: int, size: int, priorities: torch.Tensor, **kwargs) -> TensorDictReplayBuffer:
    rb = _buffer(capacity, **kwargs)
    rb.extend(_transitions(size))
    rb.update_priority(torch.arange(size), priorities)
    rb.sampler.rerank()
    return rb


# ---------------------------------------------------------------- the TorchRL contract
def test_is_a_torchrl_prioritized_sampler_without_segment_trees() -> None:
    sampler = RankBasedSampler(10_000_000)
    assert isinstance(sampler, PrioritizedSampler)
    assert not hasattr(sampler, "_sum_tree")
    assert sampler._priority is None  # nothing allocated before the first write
    assert sampler.default_priority == 1.0 and sampler.reduction == "max"


def test_sample_returns_index_and_priority_weight_like_torchrl() -> None:
    rb = _buffer(1000, batch_size=32)
    rb.extend(_transitions(100))
    batch, info = rb.sample(return_info=True)
    assert set(info) >= {"index", "priority_weight"}
    assert batch["index"].shape == batch["priority_weight"].shape == (32,)
    assert batch["priority_weight"].dtype == torch.float32
    assert torch.equal(batch["marker"], batch["index"])  # the index points at the sampled rows
    assert 0 < batch["priority_weight"].min() and batch["priority_weight"].max() == 1.0


def test_plain_replay_buffer_works_too() -> None:
    rb = ReplayBuffer(storage=LazyTensorStorage(100), sampler=RankBasedSampler(100), batch_size=8)
    rb.extend(torch.arange(50))
    data, info = rb.sample(return_info=True)
    assert torch.equal(data, info["index"])
    rb.update_priority(info["index"], torch.rand(8))


# ---------------------------------------------------------------- the law through the sampler
def test_rank_frequencies_match_the_law_chi_square() -> None:
    """Slots with distinct priorities: how often each rank is drawn over 102 400 samples."""
    size = 50
    priorities = torch.randperm(size).double() + 1.0  # slot -> priority, all distinct
    rb = _filled(size, size, priorities)
    rank_of_slot = torch.empty(size, dtype=torch.long)
    rank_of_slot[priorities.argsort(descending=True)] = torch.arange(size)
    counts = torch.zeros(size)
    for _ in range(100):
        index, _ = rb.sampler.sample(rb.storage, 1024)
        counts += torch.bincount(rank_of_slot[index], minlength=size)
    expected = rb.sampler._law.probabilities(size) * counts.sum()
    assert chi2_statistic(counts, expected) < chi2_critical(size - 1)
    uniform = torch.full((size,), counts.sum().item() / size)
    assert chi2_statistic(counts, uniform) > 100 * chi2_critical(size - 1)


def test_top_rank_frequency_at_1024() -> None:
    """S = 100 000, α = 0.7: the top slot is drawn 1024·P(1) ≈ 7.6 times per batch, not once."""
    size = 100_000
    sampler = RankBasedSampler(size)
    storage = LazyTensorStorage(size)
    storage.set(torch.arange(size), TensorDict({"x": torch.zeros(size, 1)}, [size]))
    priorities = torch.rand(size)
    priorities[1234] = 5.0
    sampler.update_priority(torch.arange(size), priorities)
    sampler.rerank()
    counts = torch.tensor([(sampler.sample(storage, 1024)[0] == 1234).sum().item() for _ in range(100)])
    expected = 1024 * sampler._law.top_probability(size)
    assert expected > 7
    assert counts.min() >= 6 and counts.float().mean().item() == pytest.approx(expected, abs=0.2)


@pytest.mark.parametrize("normalize_by", ["batch", "global"])
def test_weights_equal_the_formula(normalize_by: str) -> None:
    size, beta, alpha = 200, 0.4, 0.7
    priorities = torch.rand(size) + 0.01
    rb = _filled(size, size, priorities, alpha=alpha, beta=beta, normalize_by=normalize_by)
    index, info = rb.sampler.sample(rb.storage, 128)
    rank = torch.empty(size, dtype=torch.float64)
    rank[priorities.argsort(descending=True)] = torch.arange(1, size + 1, dtype=torch.float64)
    p = rank.pow(-alpha) / torch.arange(1, size + 1, dtype=torch.float64).pow(-alpha).sum()
    raw = (size * p[index]) ** -beta
    norm = raw.max() if normalize_by == "batch" else (size * p.min()) ** -beta
    torch.testing.assert_close(info["priority_weight"], (raw / norm).float())


def test_alpha_zero_is_uniform_sampling() -> None:
    size = 40
    rb = _filled(size, size, torch.rand(size) * 10, alpha=0.0)
    counts = torch.zeros(size)
    for _ in range(100):
        index, info = rb.sampler.sample(rb.storage, 1000)
        counts += torch.bincount(index, minlength=size)
        assert torch.equal(info["priority_weight"], torch.ones(1000))
    assert chi2_statistic(counts, torch.full((size,), counts.sum() / size)) < chi2_critical(size - 1)


# ---------------------------------------------------------------- priorities
def test_new_transition_enters_at_the_top() -> None:
    rb = _filled(1000, 200, torch.linspace(0.1, 5.0, 200))
    rb.update_priority(torch.arange(200), torch.full((200,), 0.5))  # everyone below the max (5.0)
    rb.sampler.rerank()
    new_index = rb.extend(_transitions(1, seed=1))
    sampler = rb.sampler
    assert sampler.ranks()[0].item() == new_index.item() == 200  # at once, in lagged mode too
    assert sampler._priority[200].item() == pytest.approx(5.0 + sampler.eps)
    hits = sum((rb.sample(1024)["index"] == 200).sum().item() for _ in range(20))
    assert hits / (20 * 1024) == pytest.approx(sampler._law.top_probability(201), rel=0.05)


@pytest.mark.parametrize("exact", [True, False])
def test_update_priority_moves_an_index_to_rank_one(exact: bool) -> None:
    rb = _filled(500, 300, torch.rand(300), rerank_every=1 if exact else 3)
    for _ in range(1 if exact else 3):
        rb.update_priority(torch.tensor([17]), torch.tensor([50.0]))
    assert rb.sampler.ranks()[0].item() == 17
    batch = rb.sample(1024)
    assert (batch["index"] == 17).sum() >= 1024 * rb.sampler._law.top_probability(300) - 1


@pytest.mark.parametrize("exact", [True, False])
def test_update_tensordict_priority_moves_an_index_to_rank_one(exact: bool) -> None:
    rb = _filled(500, 300, torch.rand(300), rerank_every=1 if exact else 2)
    batch = rb.sample(64)
    target = batch["index"][5].item()
    td_error = torch.rand(64, 3, 1) * 0.1  # one td-error per agent, reduced with max
    td_error[batch["index"] == target] = 80.0
    batch["td_error"] = td_error
    for _ in range(1 if exact else 2):
        rb.update_tensordict_priority(batch)
    assert rb.sampler.ranks()[0].item() == target
    assert rb.sampler._priority[target].item() == pytest.approx(80.0 + rb.sampler.eps)


def test_update_tensordict_priority_is_not_a_no_op_in_torchrl() -> None:
    """TorchRL returns early unless the sampler is a PrioritizedSampler: ours must pass that gate."""
    rb = _filled(100, 100, torch.ones(100))
    batch = rb.sample(10)
    batch["td_error"] = torch.full((10,), 7.0)
    rb.update_tensordict_priority(batch)
    torch.testing.assert_close(rb.sampler._priority[batch["index"]], torch.full((10,), 7.0 + 1e-6))


@pytest.mark.parametrize(
    "reduction,expected",
    [("max", 3.0), ("min", -4.0), ("mean", 0.0), ("sum", 0.0), ("median", 1.0)],
)
def test_multi_dimensional_priorities_are_reduced(reduction: str, expected: float) -> None:
    sampler = RankBasedSampler(10, reduction=reduction, eps=0.0)
    per_agent = torch.tensor([[3.0, 1.0, -4.0]]).expand(4, 3)  # [B, n_agents]
    sampler.update_priority(torch.arange(4), per_agent)
    torch.testing.assert_close(sampler._priority[:4], torch.full((4,), abs(expected)))


def test_td_error_per_agent_through_the_buffer_uses_the_reduction() -> None:
    rb = _buffer(50, reduction="mean", eps=0.0)
    data = _transitions(4)
    data["td_error"] = torch.tensor([[1.0, 2.0, 6.0]] * 4).unsqueeze(-1)  # [B, 3, 1]
    rb.extend(data)  # extend reads the priority key, like TorchRL's prioritized buffers
    torch.testing.assert_close(rb.sampler._priority[:4], torch.full((4,), 3.0))


def test_priority_is_absolute_value_plus_eps_and_last_duplicate_counts() -> None:
    sampler = RankBasedSampler(10, eps=0.25)
    sampler.update_priority(torch.tensor([1, 2, 1]), torch.tensor([-2.0, 3.0, 4.0]))
    torch.testing.assert_close(sampler._priority[1:3], torch.tensor([4.25, 3.25]))
    assert sampler.default_priority == 4.0


def test_skipped_index_minus_one_is_ignored() -> None:
    sampler = RankBasedSampler(10)
    sampler.update_priority(torch.tensor([-1, 3, -1]), torch.tensor([9.0, 2.0, 9.0]))
    assert len(sampler) == 1 and sampler.default_priority == 2.0


def test_lagged_mode_becomes_exact_after_rerank_every_updates() -> None:
    rb = _filled(100, 100, torch.linspace(1.0, 2.0, 100), rerank_every=4)
    sampler = rb.sampler
    assert sampler.ranks()[0].item() == 99
    rb.update_priority(torch.tensor([3]), torch.tensor([100.0]))
    for _ in range(2):
        assert sampler.ranks()[0].item() == 99  # the order lags...
        rb.update_priority(torch.tensor([50]), torch.tensor([0.0]))
    assert sampler.ranks()[0].item() == 99
    rb.update_priority(torch.tensor([60]), torch.tensor([0.0]))  # ... by at most 4 calls
    assert sampler.ranks()[0].item() == 3
    exact_order = torch.argsort(sampler._priority[:100], descending=True, stable=True)
    assert set(sampler.ranks()[:90].tolist()) == set(exact_order[:90].tolist())


def test_exact_mode_ranks_match_a_full_sort_after_every_update() -> None:
    rb = _filled(2000, 1500, torch.rand(1500), merge_threshold=300)
    gen = torch.Generator().manual_seed(7)
    for _ in range(30):
        batch = rb.sample(128)
        rb.update_priority(batch["index"], torch.rand(128, generator=gen))
        rb.extend(_transitions(20))
        priority = rb.sampler._priority[:1500 + 20 * (_ + 1)].float()
        slots = torch.arange(priority.numel())
        expected = torch.tensor(sorted(slots.tolist(), key=lambda s: (-priority[s].item(), -s)))
        assert torch.equal(rb.sampler.ranks(), expected)


def test_scheduler_drives_beta_to_one() -> None:
    rb = _filled(100, 100, torch.rand(100), beta=0.4)
    scheduler = LinearScheduler(rb, param_name="beta", final_value=1.0, num_steps=6)
    for _ in range(10):
        scheduler.step()
    assert rb.sampler.beta == 1.0 and type(rb.sampler.beta) is float
    _, info = rb.sampler.sample(rb.storage, 256)
    assert info["priority_weight"].min() < 0.5  # β = 1: the top ranks get small weights
    buffer = io.BytesIO()
    torch.save(rb.sampler.state_dict(), buffer)
    buffer.seek(0)
    assert torch.load(buffer, weights_only=True)["beta"] == 1.0


# ---------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"max_capacity": 0}, "max_capacity=0"),
        ({"max_capacity": -5}, "max_capacity=-5"),
        ({"alpha": -0.1}, "alpha=-0.1"),
        ({"alpha": float("inf")}, "alpha=inf"),
        ({"beta": 1.5}, "beta=1.5"),
        ({"beta": -0.2}, "beta=-0.2"),
        ({"eps": -1.0}, "eps=-1.0"),
        ({"reduction": "prod"}, "reduction='prod'"),
        ({"normalize_by": "max"}, "normalize_by='max'"),
        ({"rerank_every": 0}, "rerank_every=0"),
        ({"merge_threshold": 0}, "merge_threshold=0"),
        ({"dtype": torch.float16}, "dtype=torch.float16"),
    ],
)
def test_bad_constructor_arguments_raise_naming_the_value(kwargs: dict, match: str) -> None:
    kwargs = {"max_capacity": 10, **kwargs}
    with pytest.raises(ValueError, match=match.replace("(", r"\(").replace(".", r"\.")):
        RankBasedSampler(**kwargs)


def test_bad_beta_from_a_scheduler_raises() -> None:
    sampler = RankBasedSampler(10)
    with pytest.raises(ValueError, match="beta=1.2"):
        sampler.beta = 1.2
    with pytest.raises(ValueError, match="alpha=-1"):
        sampler.alpha = -1


@pytest.mark.parametrize(
    "index,priority,match",
    [
        (torch.tensor([0, 10]), torch.ones(2), "got index 10"),
        (torch.tensor([0, -3]), torch.ones(2), "got index -3"),
        (torch.tensor([1, 2]), torch.tensor([1.0, float("nan")]), "priority=nan"),
        (torch.tensor([1, 2]), torch.tensor([float("inf"), 1.0]), "priority=inf"),
        (torch.tensor([1, 2]), torch.ones(3), r"shape \(3,\)"),
    ],
)
def test_bad_updates_raise_naming_the_value(index: torch.Tensor, priority: torch.Tensor, match: str) -> None:
    sampler = RankBasedSampler(10)
    with pytest.raises(ValueError, match=match):
        sampler.update_priority(index, priority)
    assert len(sampler) == 0  # nothing was written


def test_sampling_an_empty_buffer_raises() -> None:
    rb = _buffer(10)
    with pytest.raises(RuntimeError, match="empty"):
        rb.sample(4)


# ---------------------------------------------------------------- persistence
def _same_samples(first: TensorDictReplayBuffer, second: TensorDictReplayBuffer, seed: int) -> None:
    for step in range(3):
        torch.manual_seed(seed + step)
        a = first.sample(256)
        torch.manual_seed(seed + step)
        b = second.sample(256)
        assert torch.equal(a["index"], b["index"])
        assert torch.equal(a["priority_weight"], b["priority_weight"])
        assert torch.equal(a["agents", "observation"], b["agents", "observation"])


@pytest.mark.parametrize("exact", [True, False])
def test_state_dict_round_trip_is_weights_only_loadable(tmp_path: Path, exact: bool) -> None:
    rb = _filled(300, 250, torch.rand(250), rerank_every=1 if exact else 10)
    for _ in range(3):  # leave lagged updates pending: they must survive the round trip
        batch = rb.sample(32)
        rb.update_priority(batch["index"], torch.rand(32) * 3)
    LinearScheduler(rb, "beta", 1.0, 4).step()  # numpy float beta
    torch.save(rb.sampler.state_dict(), tmp_path / "sampler.pt")
    state = torch.load(tmp_path / "sampler.pt", weights_only=True)
    fresh = _buffer(300, rerank_every=1 if exact else 10)
    fresh.extend(_transitions(250))
    fresh.sampler.load_state_dict(state)
    assert fresh.sampler.beta == rb.sampler.beta
    assert torch.equal(fresh.sampler.ranks(), rb.sampler.ranks())
    _same_samples(rb, fresh, seed=11)
    for buffer in (rb, fresh):  # and they keep evolving identically (same lag position)
        for _ in range(8):
            torch.manual_seed(5)
            batch = buffer.sample(32)
            buffer.update_priority(batch["index"], torch.arange(32.0))
    assert torch.equal(fresh.sampler.ranks(), rb.sampler.ranks())


@pytest.mark.parametrize("rerank_every", [1, 10])
def test_state_dict_tensors_are_plain_cpu_tensors_even_when_empty(rerank_every: int) -> None:
    """Checkpoint code hashes them as bytes: no empty tensor with NumPy's stride 0, nothing shared with the sampler."""
    for filled in (0, 40):
        sampler = RankBasedSampler(50, rerank_every=rerank_every)
        if filled:
            sampler.update_priority(torch.arange(filled), torch.rand(filled))
        state = sampler.state_dict()
        for key, value in state.items():
            if isinstance(value, torch.Tensor):
                assert value.device.type == "cpu" and value.is_contiguous(), key
                value.reshape(-1).view(torch.uint8)  # what a checksum reads
        if filled:
            state["priority"].zero_()
            assert sampler._priority[:filled].min() > 0


def test_rb_dumps_loads_with_lazy_memmap_storage(tmp_path: Path) -> None:
    capacity = 400
    rb = _buffer(capacity, storage=LazyMemmapStorage(capacity, scratch_dir=tmp_path / "scratch"))
    rb.extend(_transitions(300))
    for _ in range(4):
        batch = rb.sample(64)
        batch["td_error"] = torch.rand(64, 3)
        rb.update_tensordict_priority(batch)
    rb.dumps(tmp_path / "dump")
    fresh = _buffer(capacity, storage=LazyMemmapStorage(capacity, scratch_dir=tmp_path / "scratch2"))
    fresh.loads(tmp_path / "dump")
    assert len(fresh) == 300
    torch.testing.assert_close(fresh.sampler._priority, rb.sampler._priority)
    assert fresh.sampler.default_priority == rb.sampler.default_priority
    _same_samples(rb, fresh, seed=3)


def test_sampler_dumps_loads_directly(tmp_path: Path) -> None:
    sampler = RankBasedSampler(50)
    sampler.update_priority(torch.arange(30), torch.rand(30))
    sampler.dumps(tmp_path / "s")
    other = RankBasedSampler(50)
    other.loads(tmp_path / "s")
    assert torch.equal(other.ranks(), sampler.ranks())
    with pytest.raises(ValueError, match="max_capacity=50"):
        RankBasedSampler(60).loads(tmp_path / "s")


def test_empty_resets_the_sampler() -> None:
    rb = _filled(100, 80, torch.rand(80) * 9)
    rb.empty()
    assert len(rb.sampler) == 0 and rb.sampler.default_priority == 1.0
    rb.extend(_transitions(5))
    assert len(rb.sampler) == 5
    assert rb.sample(10)["index"].max() < 5


# ---------------------------------------------------------------- storages and devices
def test_buffer_helper_and_prefilled_storage() -> None:
    rb = make_rank_based_buffer(64, batch_size=16, alpha=0.5)
    rb.extend(_transitions(20))
    assert rb.sample()["priority_weight"].shape == (16,)
    assert rb.sampler.alpha == 0.5 and rb.sampler.exact


def test_storage_filled_before_the_buffer_is_ranked_at_default_priority() -> None:
    storage = LazyTensorStorage(30)
    storage.set(torch.arange(12), _transitions(12))
    rb = TensorDictReplayBuffer(storage=storage, sampler=RankBasedSampler(30), batch_size=8)
    assert len(rb.sampler) == 12  # TorchRL's prioritized-sampler initialisation reached us
    assert rb.sample()["index"].max() < 12


def test_two_dimensional_storage() -> None:
    storage = LazyTensorStorage(20, ndim=2)
    rb = TensorDictReplayBuffer(storage=storage, sampler=RankBasedSampler(20), batch_size=16)
    rb.extend(TensorDict({"x": torch.arange(20).reshape(5, 4)}, [5, 4]))  # stored as [4, 5]
    batch = rb.sample()
    assert batch["index"].shape == (16, 2)
    rows, columns = batch["index"].unbind(-1)
    torch.testing.assert_close(batch["x"], columns * 4 + rows)
    rb.update_priority(torch.tensor([[2, 3]]), torch.tensor([99.0]))
    rb.sampler.rerank()
    assert rb.sampler.ranks()[0].item() == 2 * storage.shape[1] + 3


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_follows_a_cuda_storage() -> None:
    rb = _buffer(1000, storage=LazyTensorStorage(1000, device="cuda"))
    rb.extend(_transitions(500).to("cuda"))
    batch = rb.sample(256)
    assert rb.sampler.device.type == "cuda" and batch["index"].device.type == "cuda"
    batch["td_error"] = torch.rand(256, 3, device="cuda")
    rb.update_tensordict_priority(batch)
    cpu = RankBasedSampler(1000)
    cpu.load_state_dict(rb.sampler.state_dict())
    assert torch.equal(cpu.ranks(), rb.sampler.ranks().cpu())


class _ReferenceSampler:
    """The sampler's contract written out plainly (a full sort per sample, ``torch.searchsorted``, Python loops):
    priorities ``|δ| + eps`` (last value of a repeated slot wins, ``-1`` skipped), ranks by (float32 priority,
    slot) descending, stratified draws through the exact CDF, shuffled, weights ``(S·P(k))^-β`` over the batch
    maximum. Exact mode only."""

    def __init__(self, capacity: int, alpha: float, beta: float, eps: float, dtype: torch.dtype) -> None:
        self.alpha, self.beta, self.eps, self.dtype = alpha, beta, eps, dtype
        self.priority = torch.zeros(capacity, dtype=dtype)
        self.ranked = torch.zeros(capacity, dtype=torch.bool)
        self.max_priority = None

    def update(self, index: torch.Tensor, priority: torch.Tensor | None) -> None:
        index = index.reshape(-1)
        if priority is None:  # mark_update
            priority = torch.full(index.shape, 1.0 if self.max_priority is None else self.max_priority)
        for slot, value in zip(index.tolist(), priority.reshape(-1).double().abs().tolist()):
            if slot == -1:
                continue
            self.max_priority = value if self.max_priority is None else max(self.max_priority, value)
            self.priority[slot] = torch.tensor(value, dtype=torch.float64).to(self.dtype) + self.eps
            self.ranked[slot] = True

    def ranks(self) -> torch.Tensor:
        slots = self.ranked.nonzero().squeeze(-1).tolist()
        key = {s: (self.priority[s].float().item(), s) for s in slots}
        return torch.tensor(sorted(slots, key=lambda s: key[s], reverse=True))

    def sample(self, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
        by_rank = self.ranks()
        size = by_rank.numel()
        weight = torch.arange(1, size + 1, dtype=torch.float64) ** -self.alpha
        cdf = weight.cumsum(0)
        uniform = torch.rand(batch_size, dtype=torch.float64)
        order = torch.randperm(batch_size)
        mass = (uniform + torch.arange(batch_size, dtype=torch.float64)) * (cdf[-1] / batch_size)
        rank = torch.searchsorted(cdf, mass, right=True).clamp(max=size - 1)[order]
        raw = (size * weight[rank] / cdf[-1]) ** -self.beta
        return by_rank[rank], (raw / raw.max()).to(self.dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sampler_samples_and_ranks_as_the_reference(dtype: torch.dtype) -> None:
    """The training pattern (per-agent batches, repeated and skipped slots, new transitions, index merges):
    the same indices, ranks and priorities as :class:`_ReferenceSampler`, and its weights."""
    capacity, batch = 600, 64
    storage = LazyTensorStorage(capacity)
    storage.set(torch.arange(capacity), TensorDict({"x": torch.zeros(capacity)}, [capacity]))
    sampler = RankBasedSampler(capacity, alpha=0.7, beta=0.5, dtype=dtype, merge_threshold=100)
    reference = _ReferenceSampler(capacity, alpha=0.7, beta=0.5, eps=1e-6, dtype=dtype)
    gen = torch.Generator().manual_seed(3)
    initial = torch.rand(400, generator=gen)
    sampler.mark_update(torch.arange(400))
    reference.update(torch.arange(400), None)
    sampler.update_priority(torch.arange(400), initial)
    reference.update(torch.arange(400), initial)
    for step in range(15):
        torch.manual_seed(step)
        index, info = sampler.sample_per_agent(storage, batch, 3)
        torch.manual_seed(step)
        expected = [reference.sample(batch) for _ in range(3)]
        assert torch.equal(index, torch.stack([slots for slots, _ in expected])), step
        torch.testing.assert_close(info["priority_weight"], torch.stack([weight for _, weight in expected]))
        priority = torch.rand(3, batch, generator=gen) - 0.5
        index = index.clone()
        index[0, :4] = index[1, :4]  # repeated slots: the last row's value wins
        index[2, -3:] = -1  # rows a MaxValueWriter did not write
        sampler.update_priority(index, priority)
        reference.update(index, priority)
        sampler.mark_update(torch.arange(400 + step, 401 + step))  # a new transition
        reference.update(torch.arange(400 + step, 401 + step), None)
        assert torch.equal(sampler.ranks(), reference.ranks()), step
    assert torch.equal(sampler._priority, reference.priority)
    assert sampler.default_priority == reference.max_priority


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
