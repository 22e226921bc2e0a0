"""The flocking simulator: a TorchRL env and a PettingZoo view of the same simulator."""
from flock_torchrl.envs.config import SCENARIOS, FlockingConfig, RewardConfig
from flock_torchrl.envs.flocking import STATE_KEYS, FlockingEnv
from flock_torchrl.envs.rewards import REWARD_TERM_KEYS
from flock_torchrl.envs.pettingzoo_env import FlockingParallelEnv

__all__ = [
    "FlockingConfig",
    "RewardConfig",
    "SCENARIOS",
    "FlockingEnv",
    "FlockingParallelEnv",
    "REWARD_TERM_KEYS",
    "STATE_KEYS",
]
