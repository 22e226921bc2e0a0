"""Deterministic MADDPG actors μ_i(o_i) whose actions stay inside a bounded action spec."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.modules import Actor

from flock_torchrl.modules.mlp import PerAgentMLP
from flock_torchrl.modules.sizes import NetworkSize

__all__ = ["TanhBoundedActor", "make_maddpg_actor", "bounds_from_spec"]


class TanhBoundedActor(nn.Module):
    """Per-agent deterministic policies squashed by ``tanh`` into ``[low, high]``.

    ``action = loc + scale * tanh(param)`` with ``loc = (high + low) / 2``, ``scale = (high - low) / 2`` and
    ``param`` the output of agent ``i``'s MLP (the pre-activation; openai/maddpg regularizes its square).

    Args:
        mlp: a decentralized :class:`~flock_torchrl.modules.PerAgentMLP` with ``n_agent_outputs`` equal to
            the action size.
        low: lower action bounds, ``[n_agents, action_dim]``.
        high: upper action bounds, ``[n_agents, action_dim]``.

    Examples:
        >>> import torch
        >>> from flock_torchrl.modules import PerAgentMLP, TanhBoundedActor
        >>> mlp = PerAgentMLP(8, 2, 3, centralized=False)
        >>> actor = TanhBoundedActor(mlp, low=-torch.ones(3, 2), high=torch.ones(3, 2))
        >>> action = actor(torch.randn(16, 3, 8) * 100)
        >>> bool(action.abs().max() <= 1)
        True
    """

    def __init__(self, mlp: PerAgentMLP, low: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        if mlp.centralized:
            raise ValueError("a MADDPG actor reads only its own observation: the mlp must not be centralized")
        expected = (mlp.n_agents, mlp.n_agent_outputs)
        low = torch.as_tensor(low, dtype=torch.get_default_dtype())
        high = torch.as_tensor(high, dtype=torch.get_default_dtype())
        if low.shape != expected or high.shape != expected:
            raise ValueError(f"low and high must have shape {expected}, got {tuple(low.shape)} and {tuple(high.shape)}")
        if not torch.all(high > low):
            raise ValueError(f"every high bound must exceed its low bound, got low={low} high={high}")
        self.mlp = mlp
        self.n_agents = mlp.n_agents
        self.action_dim = mlp.n_agent_outputs
        device = mlp.agent_networks[0][0].weight.device
        self.register_buffer("low", low.to(device))
        self.register_buffer("high", high.to(device))
        self.register_buffer("loc", ((high + low) / 2).to(device))
        self.register_buffer("scale", ((high - low) / 2).to(device))
        # symmetric bounds: |scale * tanh| <= scale exactly, no clamp needed
        self._symmetric = bool(torch.all(self.loc == 0))

    def squash(self, param: torch.Tensor, agent: int | None = None) -> torch.Tensor:
        """Maps pre-activations to actions in ``[low, high]`` (of one agent if ``agent`` is given)."""
        loc, scale = (self.loc, self.scale) if agent is None else (self.loc[agent], self.scale[agent])
        if self._symmetric:
            return scale * torch.tanh(param)
        low, high = (self.low, self.high) if agent is None else (self.low[agent], self.high[agent])
        # loc + scale * 1 may round one ulp past high
        return torch.clamp(torch.addcmul(loc, scale, torch.tanh(param)), low, high)

    def agent_forward(
        self,
        observation: torch.Tensor,
        agent: int,
        params: Sequence[torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Agent ``agent``'s action and pre-activation from its own observation ``[..., obs_dim]``.

        ``params`` optionally replaces the agent's parameters (see :meth:`PerAgentMLP.agent_forward`).
        """
        param = self.mlp.agent_forward(observation, agent, params)
        return self.squash(param, agent), param

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """Maps observations ``[..., n_agents, obs_dim]`` to actions ``[..., n_agents, action_dim]``."""
        return self.squash(self.mlp(observation))


def bounds_from_spec(action_spec: TensorSpec, action_key: NestedKey | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Reads ``[n_agents, action_dim]`` low/high bounds from a bounded action spec.

    Args:
        action_spec: a bounded spec (``Bounded``) of shape ``[..., n_agents, action_dim]``, or a ``Composite``
            holding one under ``action_key``. Leading (environment batch) dims must carry identical bounds.
        action_key: where to find the leaf in a ``Composite``.

    Returns:
        ``(low, high)``, each ``[n_agents, action_dim]``.
    """
    if isinstance(action_spec, Composite):
        if action_key is None:
            raise ValueError("action_key is required to read bounds from a Composite spec")
        action_spec = action_spec[action_key]
    if not isinstance(action_spec, Bounded):
        raise TypeError(f"action_spec must be bounded (torchrl.data.Bounded), got {type(action_spec).__name__}")
    low, high = action_spec.space.low, action_spec.space.high
    if not (torch.isfinite(low).all() and torch.isfinite(high).all()):
        raise ValueError("action_spec bounds must be finite")
    if low.ndim < 2:
        raise ValueError(f"action_spec must have shape [..., n_agents, action_dim], got {tuple(action_spec.shape)}")
    low_flat, high_flat = low.reshape(-1, *low.shape[-2:]), high.reshape(-1, *high.shape[-2:])
    if not (torch.all(low_flat == low_flat[0]) and torch.all(high_flat == high_flat[0])):
        raise ValueError("action bounds differ across the spec's batch dims; expected one [n_agents, action_dim] box")
    return low_flat[0].clone(), high_flat[0].clone()


def make_maddpg_actor(
    action_spec: TensorSpec,
    observation_dim: int,
    *,
    share_params: bool = False,
    depth: int = NetworkSize.depth,
    num_cells: int = NetworkSize.num_cells,
    activation_class: type[nn.Module] = nn.ReLU,
    observation_key: NestedKey = ("agents", "observation"),
    action_key: NestedKey = ("agents", "action"),
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """Builds the MADDPG policy: one deterministic actor per agent, bounded to ``action_spec``.

    Args:
        action_spec: bounded action spec ``[..., n_agents, action_dim]`` (or a ``Composite`` holding it under
            ``action_key``); ``n_agents`` and ``action_dim`` are read from it.
        observation_dim: size of one agent's observation.

    Keyword Args:
        share_params: one actor network for all agents (off by default; the paper's future work).
        depth: hidden layers. num_cells: hidden width. activation_class: hidden activation.
        observation_key: input key, ``[..., n_agents, observation_dim]``.
        action_key: output key, ``[..., n_agents, action_dim]``.
        device: parameter device.

    Returns:
        A :class:`torchrl.modules.Actor` (a ``TensorDictModule``) whose ``.module`` is a
        :class:`TanhBoundedActor`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import make_maddpg_actor
        >>> spec = Bounded(-1.0, 1.0, shape=(3, 2))
        >>> policy = make_maddpg_actor(spec, observation_dim=8)
        >>> td = policy(TensorDict({("agents", "observation"): torch.randn(4, 3, 8)}, [4]))
        >>> td["agents", "action"].shape
        torch.Size([4, 3, 2])
    """
    leaf_spec = action_spec[action_key] if isinstance(action_spec, Composite) else action_spec
    low, high = bounds_from_spec(leaf_spec)
    n_agents, action_dim = low.shape
    mlp = PerAgentMLP(
        observation_dim,
        action_dim,
        n_agents,
        centralized=False,
        share_params=share_params,
        depth=depth,
        num_cells=num_cells,
        activation_class=activation_class,
        device=device,
    )
    module = TanhBoundedActor(mlp, low, high)
    # one [n_agents, action_dim] box, whatever batch dims the env's spec carries
    agent_spec = Bounded(low=low, high=high, shape=low.shape, dtype=leaf_spec.dtype, device=module.low.device)
    return Actor(module, in_keys=[observation_key], out_keys=[action_key], spec=Composite({action_key: agent_spec}))
