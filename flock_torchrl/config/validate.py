"""Checks of composed values that a type alone cannot express (choices, ranges), naming the key."""
from __future__ import annotations

from omegaconf import DictConfig

from flock_torchrl.envs.config import OBSTACLE_ORDERS, SCENARIOS

CHOICES = {
    "algorithm.name": ("maddpg", "per_maddpg"),
    "algorithm.update_mode": ("sequential", "batched"),
    "replay.name": ("uniform", "rank", "proportional"),
    "logger.backend": ("tensorboard", "csv", "none"),
    "policy": ("maddpg", "olfati_saber", "random"),
    "env.scenario": tuple(SCENARIOS),
    "env.obstacle_order": OBSTACLE_ORDERS,
    "train.best_by": ("bar", "return"),
}
POSITIVE_INTS = ("env.num_envs", "algorithm.batch_size", "algorithm.update_every", "replay.capacity",
                 "train.episodes", "train.eval_every", "train.eval_episodes", "train.checkpoint_every",
                 "eval.episodes", "eval.num_envs")


def _get(cfg: DictConfig, dotted: str):
    node = cfg
    for part in dotted.split("."):
        node = node[part]
    return node


def validate_config(cfg: DictConfig) -> DictConfig:
    """Raises ``ValueError`` naming the first key whose value is not allowed; returns ``cfg``."""
    for key, allowed in CHOICES.items():
        value = _get(cfg, key)
        if value not in allowed:
            raise ValueError(f"config key {key}={value!r} is not one of {list(allowed)}")
    for key in POSITIVE_INTS:
        value = _get(cfg, key)
        if value < 1:
            raise ValueError(f"config key {key}={value!r} must be >= 1")
    if not 0 < cfg.algorithm.tau <= 1:
        raise ValueError(f"config key algorithm.tau={cfg.algorithm.tau!r} must be in (0, 1]")
    if not 0 < cfg.algorithm.lr_final_fraction <= 1:
        raise ValueError(
            f"config key algorithm.lr_final_fraction={cfg.algorithm.lr_final_fraction!r} must be in (0, 1]"
        )
    if not 0 <= cfg.algorithm.gamma <= 1:
        raise ValueError(f"config key algorithm.gamma={cfg.algorithm.gamma!r} must be in [0, 1]")
    if cfg.algorithm.learning_starts < cfg.algorithm.batch_size:
        raise ValueError(
            f"config key algorithm.learning_starts={cfg.algorithm.learning_starts} must be >= "
            f"algorithm.batch_size={cfg.algorithm.batch_size}"
        )
    if not str(cfg.device).startswith(("cpu", "cuda", "mps")):
        raise ValueError(f"config key device={cfg.device!r} is not a torch device")
    return cfg
