"""Networks and exploration for MADDPG: per-agent actors and centralized critics built from TorchRL modules."""

from flock_torchrl.modules.actors import TanhBoundedActor, bounds_from_spec, make_maddpg_actor
from flock_torchrl.modules.critics import CentralizedCritic, make_maddpg_critic
from flock_torchrl.modules.exploration import AnnealedGaussianNoise
from flock_torchrl.modules.mlp import PerAgentMLP

__all__ = [
    "AnnealedGaussianNoise",
    "CentralizedCritic",
    "PerAgentMLP",
    "TanhBoundedActor",
    "bounds_from_spec",
    "make_maddpg_actor",
    "make_maddpg_critic",
]
