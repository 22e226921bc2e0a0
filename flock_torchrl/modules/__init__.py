"""Networks and exploration for MADDPG: per-agent actors and centralized critics built from TorchRL modules, and
N-agnostic set networks shared by all agents (:mod:`flock_torchrl.modules.set_networks`)."""

from flock_torchrl.modules.actors import TanhBoundedActor, bounds_from_spec, make_maddpg_actor
from flock_torchrl.modules.critics import CentralizedCritic, make_maddpg_critic
from flock_torchrl.modules.exploration import AnnealedGaussianNoise
from flock_torchrl.modules.local_critic import LocalCritic, make_local_critic
from flock_torchrl.modules.mlp import PerAgentMLP
from flock_torchrl.modules.set_networks import DeepSetsActor, PooledCritic, make_set_actor, make_set_critic

__all__ = [
    "AnnealedGaussianNoise",
    "CentralizedCritic",
    "DeepSetsActor",
    "LocalCritic",
    "PerAgentMLP",
    "PooledCritic",
    "TanhBoundedActor",
    "bounds_from_spec",
    "make_maddpg_actor",
    "make_local_critic",
    "make_maddpg_critic",
    "make_set_actor",
    "make_set_critic",
]
