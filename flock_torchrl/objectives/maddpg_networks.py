"""How :class:`~flock_torchrl.objectives.MADDPGLoss` evaluates agent ``i``'s actor and critic.

Three evaluators share one interface:

* :class:`AgentwiseNetworks`, for the project's own modules (a :class:`~flock_torchrl.modules.TanhBoundedActor`
  and a :class:`~flock_torchrl.modules.CentralizedCritic`): it runs agent ``i``'s network alone
  (``agent_forward``) with the online, target or detached tensors of that agent only.
* :class:`SetNetworks`, for the project's set networks (a :class:`~flock_torchrl.modules.DeepSetsActor` and a
  :class:`~flock_torchrl.modules.PooledCritic`, one set of weights for every agent): it evaluates agent ``i``'s
  row of each network only (``agent_forward``), so a loss for agent ``i`` costs one robot's row, not ``N``.
* :class:`LocalNetworks`, the same for a set actor and a :class:`~flock_torchrl.modules.local_critic.LocalCritic`:
  agent ``i``'s target value reads the target actions of ``i`` and its K nearest robots only, so only those
  ``K + 1`` target-actor rows are computed.
* :class:`TensorDictNetworks`, for any actor and critic ``TensorDictModule`` (TorchRL's ``Actor``,
  ``ProbabilisticActor`` with ``TanhDelta``, ``ValueOperator`` over a ``MultiAgentMLP``, ...): it runs the
  whole network on the keys it reads and takes agent ``i``'s slice of what it writes, swapping target or
  detached parameters in with ``TensorDictParams.to_module``.

Both compute the same quantities; the loss (the math of eq. (5)-(7) and (11)) is written once on top of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.modules.actors import TanhBoundedActor
from flock_torchrl.modules.critics import CentralizedCritic
from flock_torchrl.modules.local_critic import LocalCritic
from flock_torchrl.modules.set_networks import DeepSetsActor, PooledCritic

__all__ = ["AgentwiseNetworks", "LocalNetworks", "LossKeys", "NetworkParameters", "SetNetworks", "TensorDictNetworks",
           "find_n_agents", "project_local_modules", "project_modules", "project_set_modules"]


@dataclass(frozen=True)
class LossKeys:
    """The tensordict keys of one MADDPG loss, unravelled: what the loss and its evaluator read and write.

    Built from a loss's ``tensor_keys`` (and rebuilt on every ``set_keys``), so an evaluator never reads the
    loss's own attributes for them.

    Examples:
        >>> from types import SimpleNamespace
        >>> names = SimpleNamespace(observation=("agents", "observation"), action=("agents", "action"),
        ...     reward=("agents", "reward"), terminated="terminated", priority="td_error",
        ...     priority_weight="priority_weight", state_action_value=("agents", "state_action_value"),
        ...     param=("agents", "param"))
        >>> LossKeys.from_tensor_keys(names).next_observation
        ('next', 'agents', 'observation')
    """

    observation: NestedKey
    next_observation: NestedKey
    action: NestedKey
    next_reward: NestedKey
    next_terminated: NestedKey
    priority: NestedKey
    priority_weight: NestedKey
    value: NestedKey
    param: NestedKey

    @classmethod
    def from_tensor_keys(cls, keys: Any) -> LossKeys:
        """The keys of a loss whose ``tensor_keys`` are ``keys`` (next-step keys are read under ``"next"``)."""
        return cls(
            observation=unravel_key(keys.observation),
            next_observation=unravel_key(("next", keys.observation)),
            action=unravel_key(keys.action),
            next_reward=unravel_key(("next", keys.reward)),
            next_terminated=unravel_key(("next", keys.terminated)),
            priority=unravel_key(keys.priority),
            priority_weight=unravel_key(keys.priority_weight),
            value=unravel_key(keys.state_action_value),
            param=unravel_key(keys.param),
        )


class NetworkParameters(Protocol):
    """What an evaluator needs from the module that owns the networks' parameters (a TorchRL ``LossModule``
    after ``convert_to_functional(..., create_target_params=True)`` of an actor and a value network)."""

    actor_network: TensorDictModuleBase
    value_network: TensorDictModuleBase
    actor_network_params: TensorDictBase
    value_network_params: TensorDictBase
    target_actor_network_params: TensorDictBase
    target_value_network_params: TensorDictBase


def project_modules(
    actor_network: nn.Module, value_network: nn.Module
) -> tuple[TanhBoundedActor, CentralizedCritic] | None:
    """The project's actor and critic modules inside the two networks, or ``None`` if either is something else.

    Examples:
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
        >>> actor, critic = make_maddpg_actor(Bounded(-1.0, 1.0, shape=(2, 2)), 4), make_maddpg_critic(2, 4, 2)
        >>> [type(m).__name__ for m in project_modules(actor, critic)]
        ['TanhBoundedActor', 'CentralizedCritic']
    """
    return _wrapped_pair(actor_network, value_network, TanhBoundedActor, CentralizedCritic)


def project_set_modules(
    actor_network: nn.Module, value_network: nn.Module
) -> tuple[DeepSetsActor, PooledCritic] | None:
    """The project's set actor and pooled critic inside the two networks, or ``None`` if either is something else.

    Examples:
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import make_set_actor, make_set_critic
        >>> actor = make_set_actor(Bounded(-1.0, 1.0, shape=(3, 2)), rho_c=0.2)
        >>> [type(m).__name__ for m in project_set_modules(actor, make_set_critic(2, rho_c=0.2))]
        ['DeepSetsActor', 'PooledCritic']
    """
    return _wrapped_pair(actor_network, value_network, DeepSetsActor, PooledCritic)


def project_local_modules(
    actor_network: nn.Module, value_network: nn.Module
) -> tuple[DeepSetsActor, LocalCritic] | None:
    """The project's set actor and local critic inside the two networks, or ``None`` if either is something else."""
    return _wrapped_pair(actor_network, value_network, DeepSetsActor, LocalCritic)


def _wrapped_pair(actor_network: nn.Module, value_network: nn.Module, actor_type: type, critic_type: type
                  ) -> tuple[nn.Module, nn.Module] | None:
    """The ``.module`` of each network if they are of the two types, else ``None``."""
    actor, critic = getattr(actor_network, "module", None), getattr(value_network, "module", None)
    return (actor, critic) if isinstance(actor, actor_type) and isinstance(critic, critic_type) else None


def find_n_agents(network: nn.Module) -> int | None:
    """The ``n_agents`` that the submodules of ``network`` declare (e.g. a ``MultiAgentMLP``), or ``None``.

    Raises:
        ValueError: if two submodules declare different numbers of agents.

    Examples:
        >>> from torch import nn
        >>> from torchrl.modules import MultiAgentMLP
        >>> find_n_agents(nn.Sequential(MultiAgentMLP(4, 2, 3, centralized=False, share_params=False), nn.Tanh()))
        3
        >>> find_n_agents(nn.Linear(4, 2)) is None
        True
    """
    found = {m.n_agents for m in network.modules() if isinstance(getattr(m, "n_agents", None), int)}
    if len(found) > 1:
        raise ValueError(f"the submodules of {type(network).__name__} declare different n_agents: {sorted(found)}")
    return found.pop() if found else None


class AgentwiseNetworks:
    """Evaluates one agent's own network of a :class:`TanhBoundedActor` / :class:`CentralizedCritic` pair.

    Agent ``i``'s parameters are separate tensors (:class:`~flock_torchrl.modules.PerAgentMLP`), so
    :meth:`actor_params` / :meth:`critic_params` are clean per-agent groups and a loss for agent ``i`` costs one
    agent's network, not ``N``.

    Args:
        owner: the module that owns the parameters (online and target), the loss.
        keys: the loss's tensordict keys.
        actor: the owner's actor module. critic: the owner's critic module.
    """

    def __init__(
        self, owner: NetworkParameters, keys: LossKeys, actor: TanhBoundedActor, critic: CentralizedCritic
    ) -> None:
        if actor.n_agents != critic.n_agents or actor.action_dim != critic.action_dim:
            raise ValueError(
                f"actor ({actor.n_agents} agents, action_dim {actor.action_dim}) and critic ({critic.n_agents} "
                f"agents, action_dim {critic.action_dim}) disagree"
            )
        self.owner, self.keys, self.actor, self.critic = owner, keys, actor, critic
        self.n_agents = actor.n_agents
        self._target_cache: dict[str, list[list[torch.Tensor]]] | None = None

    def actor_params(self, agent: int) -> list[nn.Parameter]:
        """Agent ``agent``'s own actor tensors."""
        return self.actor.mlp.agent_parameters(agent)

    def critic_params(self, agent: int) -> list[nn.Parameter]:
        """Agent ``agent``'s own critic tensors."""
        return self.critic.mlp.agent_parameters(agent)

    def network_in_keys(self) -> list[NestedKey]:
        """The keys the networks read: the loss's observation and action keys."""
        return [self.keys.observation, self.keys.action]

    def target_params(self) -> dict[str, list[list[torch.Tensor]]]:
        """Each agent's target tensors, ``{"actor": [agent][position], "critic": ...}``, in parameter order."""
        return self._targets()

    def clear_cache(self) -> None:
        """Forgets the per-agent target tensors; the owner calls it when its tensors may have been replaced
        (``.to()``, dtype casts, ``load_state_dict(assign=True)``, copies)."""
        self._target_cache = None

    def _targets(self) -> dict[str, list[list[torch.Tensor]]]:
        """Per-agent target tensors, built once until :meth:`clear_cache`."""
        if self._target_cache is None:
            owner = self.owner
            self._target_cache = {
                "actor": _target_lists(owner.actor_network_params, owner.target_actor_network_params,
                                       self.actor_params, self.n_agents),
                "critic": _target_lists(owner.value_network_params, owner.target_value_network_params,
                                        self.critic_params, self.n_agents),
            }
        return self._target_cache

    def target_next_action(self, tensordict: TensorDictBase, agent: int | None = None) -> torch.Tensor:
        """Every agent's target action at the next observation, ``[*B, N, action_dim]``, without gradient."""
        next_observation = tensordict.get(self.keys.next_observation)
        targets = self._targets()["actor"]
        with torch.no_grad():
            actions = [
                self.actor.agent_forward(next_observation[..., j, :], j, targets[j])[0] for j in range(self.n_agents)
            ]
        return torch.stack(actions, dim=-2)

    def target_value(self, tensordict: TensorDictBase, next_action: torch.Tensor, agent: int) -> torch.Tensor:
        """Target ``Q'_agent`` at the next observations and ``next_action``, ``[*B, 1]`` (call under no_grad)."""
        joint = self.critic.joint_input(tensordict.get(self.keys.next_observation), next_action)
        return self.critic.agent_forward(joint, agent, self._targets()["critic"][agent])

    def value(
        self, tensordict: TensorDictBase, action: torch.Tensor, agent: int, *, detach_params: bool = False
    ) -> torch.Tensor:
        """``Q_agent`` at the batch's observations and ``action`` ``[*B, N, action_dim]``, ``[*B, 1]``.

        ``detach_params`` evaluates it with detached parameters (the gradient reaches ``action`` only).
        """
        joint = self.critic.joint_input(tensordict.get(self.keys.observation), action)
        params = [p.detach() for p in self.critic_params(agent)] if detach_params else None
        return self.critic.agent_forward(joint, agent, params)

    def policy_action(self, tensordict: TensorDictBase, agent: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Agent ``agent``'s online action and pre-squash output, each ``[*B, action_dim]``."""
        observation = tensordict.get(self.keys.observation)
        return self.actor.agent_forward(observation[..., agent, :], agent)


class SetNetworks:
    """Evaluates agent ``i``'s row of a :class:`DeepSetsActor` / :class:`PooledCritic` pair (shared weights).

    Both networks hold one set of weights for every agent, so :meth:`actor_params` / :meth:`critic_params` are
    the whole networks for every agent (parameter sharing), as for :class:`TensorDictNetworks`; but where that
    evaluator runs a network for all ``N`` agents and slices agent ``i``, this one computes agent ``i``'s row
    alone (``agent_forward``), which gives the same values. Only the target actions need every agent.
    Target and detached parameters are swapped in with ``TensorDictParams.to_module``.

    Args:
        owner: the module that owns the parameters (online and target), the loss.
        keys: the loss's tensordict keys.
        actor: the owner's set actor module. critic: the owner's pooled critic module.
    """

    def __init__(self, owner: NetworkParameters, keys: LossKeys, actor: DeepSetsActor, critic: PooledCritic) -> None:
        self.owner, self.keys, self.actor, self.critic = owner, keys, actor, critic

    def clear_cache(self) -> None:
        """Nothing is cached: the target parameters are swapped in on each call."""

    def actor_params(self, agent: int) -> list[nn.Parameter]:
        """Every parameter of the shared actor (the same list for every agent)."""
        return _parameters(self.owner.actor_network_params)

    def critic_params(self, agent: int) -> list[nn.Parameter]:
        """Every parameter of the shared critic (the same list for every agent)."""
        return _parameters(self.owner.value_network_params)

    def network_in_keys(self) -> list[NestedKey]:
        """The keys the networks read: the loss's observation and action keys."""
        return [self.keys.observation, self.keys.action]

    def target_next_action(self, tensordict: TensorDictBase, agent: int | None = None) -> torch.Tensor:
        """Every agent's target action at the next observation, ``[*B, N, action_dim]``, without gradient."""
        next_observation = tensordict.get(self.keys.next_observation)
        with torch.no_grad(), self.owner.target_actor_network_params.to_module(self.owner.actor_network):
            # row by row: the same values as one pass, but each row's activations stay in cache (~2x faster on CPU)
            rows = [self.actor.agent_forward(next_observation, j)[0] for j in range(next_observation.shape[-2])]
        return torch.stack(rows, dim=-2)

    def target_value(self, tensordict: TensorDictBase, next_action: torch.Tensor, agent: int) -> torch.Tensor:
        """Target ``Q'_agent`` at the next observations and ``next_action``, ``[*B, 1]`` (call under no_grad)."""
        next_observation = tensordict.get(self.keys.next_observation)
        with self.owner.target_value_network_params.to_module(self.owner.value_network):
            return self.critic.agent_forward(next_observation, next_action, agent)

    def value(
        self, tensordict: TensorDictBase, action: torch.Tensor, agent: int, *, detach_params: bool = False
    ) -> torch.Tensor:
        """``Q_agent`` at the batch's observations and ``action`` ``[*B, N, action_dim]``, ``[*B, 1]``."""
        observation = tensordict.get(self.keys.observation)
        if not detach_params:
            return self.critic.agent_forward(observation, action, agent)
        with self.owner.value_network_params.detach().to_module(self.owner.value_network):
            return self.critic.agent_forward(observation, action, agent)

    def policy_action(self, tensordict: TensorDictBase, agent: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Agent ``agent``'s online action and pre-squash output, each ``[*B, action_dim]``."""
        return self.actor.agent_forward(tensordict.get(self.keys.observation), agent)


class LocalNetworks(SetNetworks):
    """:class:`SetNetworks` for a :class:`~flock_torchrl.modules.local_critic.LocalCritic` (model=local).

    Agent ``i``'s value reads the actions of ``i`` and of its K nearest robots, so the target actions its TD target
    needs are those ``K + 1`` target-actor rows: a critic step costs the same at any N.
    """

    def target_next_action(self, tensordict: TensorDictBase, agent: int | None = None) -> torch.Tensor:
        """The target actions ``[*B, N, action_dim]`` that agent ``agent``'s target value reads (every agent's
        if ``agent`` is ``None``); the rows of robots it does not read are zeros. Without gradient."""
        if agent is None:
            return super().target_next_action(tensordict)
        next_observation = tensordict.get(self.keys.next_observation)
        neighbours = self.critic.neighbour_ids(next_observation, agent)  # [*B, K]
        rows = torch.cat([torch.full_like(neighbours[..., :1], agent), neighbours], dim=-1)  # [*B, K + 1]
        features = next_observation.shape[-1]
        observed = torch.gather(next_observation, -2, rows.unsqueeze(-1).expand(*rows.shape, features))
        with torch.no_grad(), self.owner.target_actor_network_params.to_module(self.owner.actor_network):
            actions = self.actor.rows_forward(observed, next_observation.shape[-2])[0]
        joint = actions.new_zeros(*next_observation.shape[:-1], actions.shape[-1])
        return joint.scatter(-2, rows.unsqueeze(-1).expand_as(actions), actions)


class TensorDictNetworks:
    """Evaluates any actor / critic ``TensorDictModule`` and takes agent ``i``'s slice of its outputs.

    The actor is run in deterministic mode (``ExplorationType.DETERMINISTIC``: a ``ProbabilisticActor`` with
    ``TanhDelta`` returns its mode, exploration-noise modules add nothing) on the keys it reads, and must write
    the loss's ``action`` key ``[*B, N, action_dim]``; if it also writes the ``param`` key (the distribution
    parameter of a ``ProbabilisticActor``), that is what the actor regularizer squares. The critic is run on
    the keys it reads, with the loss's ``action`` key replaced by the actions to evaluate, and must write the
    ``state_action_value`` key ``[*B, N, 1]``. Next-step inputs are read under ``"next"``.

    The parameters of such networks are usually stacked over agents (``MultiAgentMLP``): agent ``i`` owns a
    slice of each tensor, not tensors of its own. :meth:`actor_params` / :meth:`critic_params` therefore return
    every parameter of the network, for every agent; agent ``i``'s losses give zero gradient outside agent
    ``i``'s slice.

    Args:
        owner: the module that owns the parameters (online and target) and the networks, the loss.
        keys: the loss's tensordict keys.
        n_agents: number of agents.
    """

    def __init__(self, owner: NetworkParameters, keys: LossKeys, n_agents: int) -> None:
        self.owner, self.keys = owner, keys
        self.n_agents = n_agents

    def clear_cache(self) -> None:
        """Nothing is cached: the target parameters are swapped in on each call."""

    def actor_params(self, agent: int) -> list[nn.Parameter]:
        """Every parameter of the actor network (the same list for every agent)."""
        return _parameters(self.owner.actor_network_params)

    def critic_params(self, agent: int) -> list[nn.Parameter]:
        """Every parameter of the critic network (the same list for every agent)."""
        return _parameters(self.owner.value_network_params)

    def network_in_keys(self) -> list[NestedKey]:
        """The keys the two networks read (each once)."""
        keys = [unravel_key(key) for key in (*self.owner.actor_network.in_keys, *self.owner.value_network.in_keys)]
        return list(dict.fromkeys(keys))

    def target_next_action(self, tensordict: TensorDictBase, agent: int | None = None) -> torch.Tensor:
        """The target actor's actions on the ``"next"`` inputs, ``[*B, N, action_dim]``, without gradient."""
        next_td = tensordict.get("next")
        with torch.no_grad():
            out = self._run_actor(next_td, self.owner.target_actor_network_params)
        return self._read(out, self.keys.action, "actor_network", self.owner.actor_network)

    def target_value(self, tensordict: TensorDictBase, next_action: torch.Tensor, agent: int) -> torch.Tensor:
        """Target ``Q'_agent`` on the ``"next"`` inputs and ``next_action``, ``[*B, 1]`` (call under no_grad)."""
        values = self._run_critic(tensordict.get("next"), next_action, self.owner.target_value_network_params)
        return values[..., agent, :]

    def value(
        self, tensordict: TensorDictBase, action: torch.Tensor, agent: int, *, detach_params: bool = False
    ) -> torch.Tensor:
        """``Q_agent`` on the batch's inputs with ``action`` in place of the batch's, ``[*B, 1]``."""
        params = self.owner.value_network_params.detach() if detach_params else None
        return self._run_critic(tensordict, action, params)[..., agent, :]

    def policy_action(self, tensordict: TensorDictBase, agent: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Agent ``agent``'s slice of the online actor's action and ``param`` outputs (``None`` if not written)."""
        out = self._run_actor(tensordict, None)
        action = self._read(out, self.keys.action, "actor_network", self.owner.actor_network)
        param = out.get(self.keys.param, None)
        return action[..., agent, :], None if param is None else param[..., agent, :]

    def _run_actor(self, source: TensorDictBase, params: TensorDictBase | None) -> TensorDictBase:
        actor = self.owner.actor_network
        inputs = source.select(*actor.in_keys)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            if params is None:
                return actor(inputs)
            with params.to_module(actor):
                return actor(inputs)

    def _run_critic(
        self, source: TensorDictBase, action: torch.Tensor, params: TensorDictBase | None
    ) -> torch.Tensor:
        critic = self.owner.value_network
        inputs = source.select(*critic.in_keys, strict=False)
        inputs.set(self.keys.action, action)
        if params is None:
            out = critic(inputs)
        else:
            with params.to_module(critic):
                out = critic(inputs)
        return self._read(out, self.keys.value, "value_network", critic)

    def _read(self, out: TensorDictBase, key: NestedKey, name: str, network: TensorDictModuleBase) -> torch.Tensor:
        """``out[key]``, checked to be ``[*B, n_agents, features]``."""
        value = out.get(key, None)
        if value is None:
            raise KeyError(
                f"{name} wrote no {key!r} (its out_keys are {network.out_keys}); rename with loss.set_keys(...)"
            )
        if value.ndim < 2 or value.shape[-2] != self.n_agents:
            raise ValueError(
                f"{name} wrote {key!r} of shape {tuple(value.shape)}; expected [..., {self.n_agents}, features]"
            )
        return value


def _parameters(params: TensorDictBase) -> list[nn.Parameter]:
    """The trainable leaves of a parameter TensorDict (its buffers left out), in key order."""
    return [value for value in params.values(True, True) if isinstance(value, nn.Parameter)]


def _target_lists(
    params: TensorDictBase,
    target_params: TensorDictBase,
    agent_params: Callable[[int], list[nn.Parameter]],
    n_agents: int,
) -> list[list[torch.Tensor]]:
    """For each agent, the target tensors that mirror ``agent_params(agent)``, matched by parameter key."""
    key_of = {id(value): key for key, value in params.items(True, True)}
    return [[target_params.get(key_of[id(p)]) for p in agent_params(agent)] for agent in range(n_agents)]
