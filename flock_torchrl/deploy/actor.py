"""The deterministic actor of a checkpoint as a plain ``nn.Module``: observations to actions, nothing else."""
from __future__ import annotations

from typing import Any

import torch
from omegaconf import OmegaConf
from torch import nn

from flock_torchrl.build import make_env
from flock_torchrl.evaluation import load_policy
from flock_torchrl.modules.actors import TanhBoundedActor
from flock_torchrl.modules.set_networks import DeepSetsActor

__all__ = ["DeployedActor", "deployed_actor"]


class DeployedActor(nn.Module):
    """The flock's decentralised actors, or one robot's, on plain tensors.

    ``robot=None``: ``observation`` ``[batch, N, obs_dim]`` (the env's ``("agents", "observation")``) to
    ``action`` ``[batch, N, action_dim]``. ``robot=i``: robot ``i``'s ``[batch, obs_dim]`` to its
    ``[batch, action_dim]``, what one robot carries. The action is bounded as in training (``tanh`` into the
    action spec's bounds); there is no exploration noise.

    Args:
        actor: the project's per-robot :class:`~flock_torchrl.modules.TanhBoundedActor` or the shared
            :class:`~flock_torchrl.modules.DeepSetsActor`.
        robot: which robot's actor, or ``None`` for the whole flock.
        n_robots: the trained flock size (a set policy's single-robot observation layout depends on it).
        obs_dim: the trained observation length (the shape of the example a file is traced with).
    """

    def __init__(self, actor: TanhBoundedActor | DeepSetsActor, robot: int | None, n_robots: int,
                 obs_dim: int) -> None:
        super().__init__()
        self.actor, self.robot, self.n_robots, self.obs_dim = actor, robot, n_robots, obs_dim

    def example_observation(self, batch: int = 2) -> torch.Tensor:
        """A float32 observation of the trained shape (zeros: only the shape matters for tracing)."""
        shape = (batch, self.obs_dim) if self.robot is not None else (batch, self.n_robots, self.obs_dim)
        return torch.zeros(shape)

    @property
    def is_set_policy(self) -> bool:
        """Whether one set of weights serves any number of robots (``model=deepsets``)."""
        return isinstance(self.actor, DeepSetsActor)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if self.robot is None:
            action = self.actor(observation)
            return action[0] if isinstance(action, tuple) else action
        if self.is_set_policy:
            # robot i's row alone: the set policy's action depends on its own observation only
            return self.actor.rows_forward(observation.unsqueeze(-2), self.n_robots)[0].squeeze(-2)
        return self.actor.agent_forward(observation, self.robot)[0]


def deployed_actor(payload: dict[str, Any], robot: int | None = None) -> DeployedActor:
    """The deployable actor of a loaded training or exported checkpoint (``load_checkpoint``'s payload).

    Raises:
        ValueError: ``robot`` outside ``[0, N)``, naming both.
    """
    env_cfg = OmegaConf.create(payload["config"]["env"])
    env = make_env(env_cfg, num_envs=1, seed=0, device="cpu")
    n_robots = env.config.n_robots
    if robot is not None and not (isinstance(robot, int) and 0 <= robot < n_robots):
        raise ValueError(f"--robot {robot} is not a robot of this {n_robots}-robot policy (0 to {n_robots - 1})")
    module = load_policy(payload, env).module
    if not isinstance(module, (TanhBoundedActor, DeepSetsActor)):
        raise ValueError(f"cannot deploy an actor of type {type(module).__name__}")
    obs_dim = env.observation_spec["agents", "observation"].shape[-1]
    return DeployedActor(module, robot, n_robots, obs_dim).eval()
