"""Rank-based prioritized experience replay for TorchRL (paper §IV.A.2).

Depends on torch, torchrl, tensordict, numpy and numba (the compiled ranking and inverse CDF, ``_compiled.py``).
"""
from flock_torchrl.replay.buffer import make_rank_based_buffer, sample_per_agent
from flock_torchrl.replay.power_law import PowerLawRanks
from flock_torchrl.replay.rank_sampler import RankBasedSampler
from flock_torchrl.replay.storage import GatherTensorStorage

__all__ = ["RankBasedSampler", "GatherTensorStorage", "PowerLawRanks", "make_rank_based_buffer", "sample_per_agent"]
