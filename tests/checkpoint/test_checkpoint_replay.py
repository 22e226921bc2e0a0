"""A replay buffer's state survives a weights-only checkpoint: the refilled buffer samples what the original would
have sampled next, with the same importance weights, and then writes where the original would have written."""
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler, RandomSampler

from flock_torchrl.replay import RankBasedSampler
from flock_torchrl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from flock_torchrl.trainers.resume_state import load_replay_state, replay_state

CAPACITY, FILLED, BATCH = 64, 40, 8
SAMPLERS = {
    "proportional": lambda: PrioritizedSampler(max_capacity=CAPACITY, alpha=0.6, beta=0.4),
    "rank": lambda: RankBasedSampler(max_capacity=CAPACITY, alpha=0.7, beta=0.5),
}


def _buffer(sampler) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(storage=LazyTensorStorage(CAPACITY), sampler=sampler, batch_size=BATCH,
                                  priority_key="td_error")


def _filled(kind: str) -> TensorDictReplayBuffer:
    buffer = _buffer(SAMPLERS[kind]())
    data = TensorDict({"x": torch.arange(FILLED, dtype=torch.float32).unsqueeze(-1)}, [FILLED])
    buffer.extend(data)
    generator = torch.Generator().manual_seed(0)
    buffer.update_priority(torch.arange(FILLED), torch.rand(FILLED, generator=generator) + 0.01)
    return buffer


def _next_samples(buffer: TensorDictReplayBuffer):
    torch.manual_seed(1)
    np.random.seed(1)  # TorchRL's prioritized sampler draws on the CPU with NumPy's global generator
    batch = buffer.sample()
    return batch["index"], batch["priority_weight"], batch["x"]


@pytest.mark.parametrize("kind", sorted(SAMPLERS))
def test_a_refilled_buffer_samples_and_writes_as_the_original(kind, tmp_path):
    original = _filled(kind)
    path = save_checkpoint({"replay": replay_state(original)}, tmp_path / "c.pt")  # read back weights-only
    restored = _buffer(SAMPLERS[kind]())
    load_replay_state(restored, load_checkpoint(path)["replay"])
    for got, expected in zip(_next_samples(restored), _next_samples(original)):
        torch.testing.assert_close(got, expected, rtol=0, atol=0)
    assert restored.sampler.beta == original.sampler.beta
    extra = TensorDict({"x": torch.full((3, 1), -1.0)}, [3])
    assert restored.extend(extra).tolist() == original.extend(extra).tolist() == [FILLED, FILLED + 1, FILLED + 2]


def test_a_sampler_state_of_another_kind_is_refused_naming_both():
    state = replay_state(_filled("proportional"))
    with pytest.raises(CheckpointError, match="holds a torchrl_prioritized sampler state; this run uses RandomSampler"):
        load_replay_state(_buffer(RandomSampler()), state)
