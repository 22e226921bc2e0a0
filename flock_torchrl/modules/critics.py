"""Centralized MADDPG critics Q_i(x, a_1..a_N), one per agent, with x = (o_1..o_N)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from flock_torchrl.modules.mlp import PerAgentMLP
from flock_torchrl.modules.sizes import NetworkSize

__all__ = ["CentralizedCritic", "make_maddpg_critic"]


class CentralizedCritic(nn.Module):
    """Per-agent centralized action-value functions ``Q_i(o_1, a_1, ..., o_N, a_N)``.

    The joint input concatenates every agent's observation and action along features and flattens the agent
    dim (``[o_1, a_1, o_2, a_2, ...]``, the layout of :class:`torchrl.modules.MultiAgentMLP` with
    ``centralized=True``).

    Args:
        mlp: a centralized :class:`~flock_torchrl.modules.PerAgentMLP` with ``n_agent_inputs = obs_dim +
            action_dim`` and ``n_agent_outputs = 1``.
        observation_dim: size of one agent's observation (the rest of ``n_agent_inputs`` is the action).

    Examples:
        >>> import torch
        >>> from flock_torchrl.modules import CentralizedCritic, PerAgentMLP
        >>> critic = CentralizedCritic(PerAgentMLP(8 + 2, 1, 3, centralized=True), observation_dim=8)
        >>> critic(torch.randn(16, 3, 8), torch.randn(16, 3, 2)).shape
        torch.Size([16, 3, 1])
    """

    def __init__(self, mlp: PerAgentMLP, observation_dim: int) -> None:
        super().__init__()
        if not mlp.centralized:
            raise ValueError("a MADDPG critic reads every agent's observation and action: the mlp must be centralized")
        if mlp.n_agent_outputs != 1:
            raise ValueError(f"a critic outputs one value per agent, got n_agent_outputs={mlp.n_agent_outputs}")
        if not 0 < observation_dim < mlp.n_agent_inputs:
            raise ValueError(
                f"observation_dim must be in (0, {mlp.n_agent_inputs}) (n_agent_inputs = obs + action), "
                f"got {observation_dim!r}"
            )
        self.mlp = mlp
        self.n_agents = mlp.n_agents
        self.observation_dim = observation_dim
        self.action_dim = mlp.n_agent_inputs - observation_dim

    @staticmethod
    def joint_input(observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[..., N, obs_dim]`` and ``[..., N, action_dim]`` to the flat joint input ``[..., N * (obs + act)]``."""
        return torch.cat([observation, action], -1).flatten(-2)

    def agent_forward(
        self,
        joint_input: torch.Tensor,
        agent: int,
        params: Sequence[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """``Q_agent`` of a joint input (see :meth:`joint_input`), ``[..., 1]``; ``params`` replaces its weights."""
        return self.mlp.agent_forward(joint_input, agent, params)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """All agents' values ``[..., N, 1]``."""
        joint = self.joint_input(observation, action)
        return torch.stack([self.agent_forward(joint, agent) for agent in range(self.n_agents)], dim=-2)


def make_maddpg_critic(
    n_agents: int,
    observation_dim: int,
    action_dim: int,
    *,
    share_params: bool = False,
    agent_id: bool | None = None,
    depth: int = NetworkSize.depth,
    num_cells: int = NetworkSize.num_cells,
    activation_class: type[nn.Module] = nn.ReLU,
    observation_key: NestedKey = ("agents", "observation"),
    action_key: NestedKey = ("agents", "action"),
    value_key: NestedKey = ("agents", "state_action_value"),
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """Builds the MADDPG critics: one centralized ``Q_i(x, a_1..a_N)`` per agent.

    Args:
        n_agents: number of agents.
        observation_dim: size of one agent's observation.
        action_dim: size of one agent's action.

    Keyword Args:
        share_params: one critic network for all agents (off by default).
        agent_id: append a one-hot agent index to the critic input; defaults to ``share_params`` (a shared
            centralized critic could not tell whose return it predicts otherwise).
        depth: hidden layers. num_cells: hidden width. activation_class: hidden activation.
        observation_key, action_key: input keys, ``[..., n_agents, dim]``.
        value_key: output key, ``[..., n_agents, 1]``.
        device: parameter device.

    Returns:
        A ``TensorDictModule`` whose ``.module`` is a :class:`CentralizedCritic`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from flock_torchrl.modules import make_maddpg_critic
        >>> critic = make_maddpg_critic(3, observation_dim=8, action_dim=2)
        >>> td = TensorDict({("agents", "observation"): torch.randn(4, 3, 8),
        ...                  ("agents", "action"): torch.randn(4, 3, 2)}, [4])
        >>> critic(td)["agents", "state_action_value"].shape
        torch.Size([4, 3, 1])
    """
    mlp = PerAgentMLP(
        observation_dim + action_dim,
        1,
        n_agents,
        centralized=True,
        share_params=share_params,
        depth=depth,
        num_cells=num_cells,
        activation_class=activation_class,
        agent_id=agent_id,
        device=device,
    )
    return TensorDictModule(
        CentralizedCritic(mlp, observation_dim), in_keys=[observation_key, action_key], out_keys=[value_key]
    )
