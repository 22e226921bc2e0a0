"""Extracts one episode's positions from a rollout tensordict as numpy arrays for plotting."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase

__all__ = ["EpisodeTrace", "episode_trace"]


@dataclass(frozen=True)
class EpisodeTrace:
    """Positions of one episode, the reset state first: ``T + 1`` frames.

    Attributes:
        robot_pos: ``[T + 1, N, 2]``.
        obstacle_pos: ``[T + 1, M, 2]``.
        target_pos: ``[2]`` (the target of the episode's first state).
    """

    robot_pos: np.ndarray
    obstacle_pos: np.ndarray
    target_pos: np.ndarray

    @property
    def num_frames(self) -> int:
        return self.robot_pos.shape[0]

    @property
    def n_robots(self) -> int:
        return self.robot_pos.shape[1]

    @property
    def n_obstacles(self) -> int:
        return self.obstacle_pos.shape[1]


def _to_numpy(value: torch.Tensor) -> np.ndarray:
    return value.detach().to("cpu", torch.float64).numpy()


def episode_trace(rollout_td: TensorDictBase, env_index: int = 0) -> EpisodeTrace:
    """Positions ``("state", ...)`` at the first step followed by ``("next", "state", ...)`` of every step.

    Args:
        rollout_td: a rollout with batch ``[B, T]`` or ``[T]``.
        env_index: which env of the batch (ignored for a ``[T]`` rollout).
    """
    if not isinstance(rollout_td, TensorDictBase):
        raise TypeError(f"rollout_td must be a TensorDict, got {type(rollout_td).__name__}")
    if rollout_td.batch_dims == 2:
        b = rollout_td.batch_size[0]
        if not -b <= env_index < b:
            raise ValueError(f"env_index {env_index} out of range for a batch of {b} envs")
        rollout_td = rollout_td[env_index]
    elif rollout_td.batch_dims != 1:
        raise ValueError(f"rollout_td must have batch [B, T] or [T], got {list(rollout_td.batch_size)}")

    def frames(name: str) -> torch.Tensor | None:
        first = rollout_td.get(("state", name), None)
        after = rollout_td.get(("next", "state", name), None)
        if first is None or after is None:
            return None
        return torch.cat([first[:1], after], dim=0)

    robots = frames("robot_pos")
    if robots is None:
        raise KeyError("rollout has no ('state', 'robot_pos') and ('next', 'state', 'robot_pos') entries")
    obstacles = frames("obstacle_pos")
    if obstacles is None:
        obstacles = robots.new_zeros(robots.shape[0], 0, 2)
    target = rollout_td.get(("state", "target_pos"))[0]
    return EpisodeTrace(_to_numpy(robots), _to_numpy(obstacles), _to_numpy(target))
