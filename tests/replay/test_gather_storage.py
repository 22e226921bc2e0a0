"""GatherTensorStorage returns exactly what LazyTensorStorage returns, faster."""
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from flock_torchrl.replay import GatherTensorStorage, RankBasedSampler


def _transitions(n: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict({
        "agents": TensorDict({"observation": torch.randn(n, 3, 5, generator=g),
                              "action": torch.randn(n, 3, 2, generator=g)}, [n, 3]),
        "next": TensorDict({"terminated": torch.rand(n, 1, generator=g) > 0.5}, [n]),
    }, [n])


@pytest.mark.parametrize("index", [torch.tensor([4, 0, 9, 4]), torch.tensor([-1, 2]), torch.arange(10)])
def test_get_matches_lazy_tensor_storage(index):
    fast, ref = GatherTensorStorage(20), LazyTensorStorage(20)
    for storage in (fast, ref):
        TensorDictReplayBuffer(storage=storage).extend(_transitions(10))
    got, expected = fast.get(index), ref.get(index)
    assert got.batch_size == expected.batch_size and got["agents"].batch_size == expected["agents"].batch_size
    assert (got == expected).all()


def test_slices_and_out_of_range():
    storage = GatherTensorStorage(20)
    TensorDictReplayBuffer(storage=storage).extend(_transitions(10))
    assert (storage.get(slice(2, 5))["agents", "action"] == _transitions(10)[2:5]["agents", "action"]).all()
    with pytest.raises(IndexError, match="10 items"):
        storage.get(torch.tensor([10]))


def test_works_under_a_prioritized_buffer():
    rb = TensorDictReplayBuffer(storage=GatherTensorStorage(100), sampler=RankBasedSampler(100), batch_size=16,
                                priority_key="td_error")
    rb.extend(_transitions(50))
    batch = rb.sample()
    assert batch.batch_size == (16,) and "priority_weight" in batch.keys()
    assert (batch["agents", "action"] == rb.storage.get(batch["index"])["agents", "action"]).all()
