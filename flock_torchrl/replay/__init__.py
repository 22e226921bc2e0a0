"""Rank-based prioritized experience replay for TorchRL (paper §IV.A.2).

Depends on torch, torchrl, tensordict, numpy and (for the compiled CPU index, optional at run time) numba.
"""
from flock_torchrl.replay.buffer import make_rank_based_buffer, sample_per_agent
from flock_torchrl.replay.power_law import PowerLawRanks
from flock_torchrl.replay.compiled_index import CompiledRankIndex, make_rank_index
from flock_torchrl.replay.rank_index import RankIndex
from flock_torchrl.replay.rank_sampler import RankBasedSampler
from flock_torchrl.replay.storage import GatherTensorStorage

__all__ = [
    "RankBasedSampler", "GatherTensorStorage", "PowerLawRanks", "RankIndex", "CompiledRankIndex", "make_rank_index",
    "make_rank_based_buffer", "sample_per_agent",
]
