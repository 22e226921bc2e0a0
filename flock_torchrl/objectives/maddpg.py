"""Textbook MADDPG (Lowe et al. 2017; eq. (5)-(7) and (11) of the flocking paper) as a TorchRL ``LossModule``."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictParams
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators

from flock_torchrl.config.maddpg import MADDPGConfig
from flock_torchrl.objectives.functional import actor_loss, critic_loss, td_target, with_own_action
from flock_torchrl.objectives.maddpg_networks import (
    AgentwiseNetworks,
    LocalNetworks,
    LossKeys,
    SetNetworks,
    TensorDictNetworks,
    find_n_agents,
    project_local_modules,
    project_modules,
    project_set_modules,
)

__all__ = ["MADDPGLoss"]


class MADDPGLoss(LossModule):
    r"""MADDPG losses for ``N`` deterministic actors and ``N`` centralized critics.

    For agent ``i`` and a batch of joint transitions ``(x, a, r, x')`` with ``x = (o_1..o_N)``:

    * critic (eq. (5), (6), (11)): ``y = r_i + γ (1 - terminated) Q'_i(x', μ'_1(o'_1), ..., μ'_N(o'_N))``
      with target actors ``μ'`` and target critic ``Q'_i``; ``δ = Q_i(x, a) - y``; loss
      ``mean_k w_k δ_k²`` with ``w`` the importance weights of a prioritized sampler (1 when absent).
      Truncation is not a terminal: a truncated transition bootstraps.
    * actor (eq. (7)): ``-mean Q_i(x, a_1, .., μ_i(o_i), .., a_N) + c · mean(param_i²)`` where only ``a_i`` is
      replaced by the policy output, the other agents' actions come from the batch (detached), ``param_i`` is
      actor ``i``'s pre-``tanh`` output (openai/maddpg's regularizer, ``c = actor_regularization``) and the
      critic is evaluated with detached parameters (as in TorchRL's ``DDPGLoss``), so the gradient reaches
      actor ``i`` only.

    Target parameters are created by :meth:`~torchrl.objectives.LossModule.convert_to_functional` and are
    updated by :class:`torchrl.objectives.SoftUpdate` (``SoftUpdate(loss, tau=0.01)``).

    The math of both losses is written once, in :mod:`flock_torchrl.objectives.functional`, which
    :class:`~flock_torchrl.objectives.BatchedMADDPGUpdate` (all agents in one stacked pass) calls too.

    Algorithm 1 steps each agent in turn; use the per-agent methods for it::

        for i in range(n_agents):
            batch = rb.sample()                             # a fresh prioritized sample per agent
            loss_value, abs_td = loss.value_loss(batch, agent=i)
            rb.update_priority(batch["index"], abs_td)      # |δ| of critic i
            step(critic_optimizer[i], loss_value)
            step(actor_optimizer[i], loss.actor_loss(batch, agent=i))
        updater.step()

    :meth:`forward` is the shared-sample variant: every agent's losses from one batch, summed over agents
    (each agent's parameters receive exactly the gradient of their own loss), with ``|δ|`` of every critic
    written to ``tensordict[priority]`` as ``[*batch, N]``.

    With one shared sample per round, the target actions ``μ'(o')`` are the same for every agent (the target
    networks change only at ``SoftUpdate``): compute them once with :meth:`target_next_action` and pass them
    as ``next_action`` to :meth:`value_loss`; the result is bit-for-bit the same.

    **Which networks.** Two kinds are accepted, with the same losses (to float rounding) on the same weights:

    * the project's modules, from :func:`~flock_torchrl.modules.make_maddpg_actor` and
      :func:`~flock_torchrl.modules.make_maddpg_critic` (the default fast path): agent ``i``'s loss runs agent
      ``i``'s network alone, and :meth:`actor_params` / :meth:`critic_params` are agent ``i``'s own tensors.
    * any other actor / critic ``TensorDictModule`` or ``TensorDictSequential``, e.g. TorchRL's
      ``ProbabilisticActor`` with ``TanhDelta`` (or an ``Actor``) over a decentralized ``MultiAgentMLP``, and a
      ``ValueOperator`` over a centralized ``MultiAgentMLP``. The actor runs in deterministic mode on the keys
      it reads and must write ``action`` ``[*B, N, action_dim]`` (and ``param``, the pre-squash output, for
      the regularizer; a ``ProbabilisticActor`` writes it as its distribution parameter); the critic reads
      the observations and actions of all agents and must write ``state_action_value`` ``[*B, N, 1]``. Both
      networks run whole and agent ``i``'s slice of their outputs is used. Their parameters are usually
      stacked over agents, so :meth:`actor_params` / :meth:`critic_params` return **all** the network's
      parameters for every agent; agent ``i``'s losses leave a zero gradient outside agent ``i``'s slice.
      :class:`~flock_torchrl.objectives.MADDPGOptimizers` then keeps one optimizer for all agents (as for
      shared parameters) and clips agent ``i``'s gradient by its own norm: with plain SGD each agent's step is
      exactly the fast path's; a stateful optimizer such as Adam shares its state over agents (one step count,
      and the other agents' slices keep moving by their running moments).

    ``TanhDelta`` computes ``c + s · tanh(param + c)`` for the box ``[c - s, c + s]``, where the project's actor
    computes ``c + s · tanh(param)``: the two agree for symmetric bounds (the flocking env's); otherwise they
    agree after shifting the last bias by ``-c``, and the regularizer then squares the shifted ``param``.

    Args:
        actor_network: the policy: the project's (from :func:`~flock_torchrl.modules.make_maddpg_actor`) or
            any ``TensorDictModule`` writing the ``action`` key (see above).
        value_network: the critics: the project's (from :func:`~flock_torchrl.modules.make_maddpg_critic`)
            or any ``TensorDictModule`` writing the ``state_action_value`` key (see above).

    Keyword Args:
        gamma: discount factor (0.95 in the paper and openai/maddpg).
        actor_regularization: coefficient of ``mean(param²)`` in the actor loss; the default is the trainer's
            (:class:`~flock_torchrl.config.MADDPGConfig`: 10x openai/maddpg's 1e-3, which let tanh saturate); 0
            disables it, as it must be for an actor that writes no ``param``.
        use_prioritized_weights: ``"auto"`` or ``True``: weight the critic loss by
            ``tensordict[priority_weight]`` when present; ``False``: ignore it.
        n_agents: number of agents; by default read from the networks' submodules (``MultiAgentMLP``,
            the project's modules). Required only when no submodule declares it.

    Raises:
        TypeError: if a network is not a ``TensorDictModuleBase``.
        ValueError: for a bad hyperparameter, or networks that disagree on the number of agents.

    Examples:
        The project's modules (fast path):

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl.objectives import SoftUpdate
        >>> from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
        >>> from flock_torchrl.objectives import MADDPGLoss
        >>> n, k, obs_dim = 3, 32, 8
        >>> actor = make_maddpg_actor(Bounded(-1.0, 1.0, shape=(n, 2)), obs_dim)
        >>> critic = make_maddpg_critic(n, obs_dim, 2)
        >>> loss = MADDPGLoss(actor, critic, gamma=0.95)
        >>> updater = SoftUpdate(loss, tau=0.01)
        >>> batch = TensorDict({
        ...     ("agents", "observation"): torch.randn(k, n, obs_dim),
        ...     ("agents", "action"): torch.rand(k, n, 2) * 2 - 1,
        ...     ("next", "agents", "observation"): torch.randn(k, n, obs_dim),
        ...     ("next", "agents", "reward"): torch.randn(k, n, 1),
        ...     ("next", "terminated"): torch.zeros(k, 1, dtype=torch.bool),
        ...     ("next", "truncated"): torch.zeros(k, 1, dtype=torch.bool),
        ...     ("next", "done"): torch.zeros(k, 1, dtype=torch.bool),
        ... }, [k])
        >>> loss_value, abs_td_error = loss.value_loss(batch, agent=0)
        >>> abs_td_error.shape
        torch.Size([32])
        >>> out = loss(batch)
        >>> sorted(key for key in out.keys() if key.startswith("loss_"))
        ['loss_actor', 'loss_value']
        >>> batch["td_error"].shape
        torch.Size([32, 3])

        TorchRL's stock modules (a ``MultiAgentMLP`` policy in a ``ProbabilisticActor`` with ``TanhDelta``, a
        ``ValueOperator`` over a centralized ``MultiAgentMLP``):

        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl.data import Composite
        >>> from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhDelta, ValueOperator
        >>> spec = Composite({("agents", "action"): Bounded(-1.0, 1.0, shape=(n, 2))})
        >>> policy = ProbabilisticActor(
        ...     TensorDictModule(MultiAgentMLP(obs_dim, 2, n, centralized=False, share_params=False),
        ...                      in_keys=[("agents", "observation")], out_keys=[("agents", "param")]),
        ...     spec=spec, in_keys=[("agents", "param")], out_keys=[("agents", "action")],
        ...     distribution_class=TanhDelta, distribution_kwargs={"low": -1.0, "high": 1.0})
        >>> q_values = ValueOperator(MultiAgentMLP(obs_dim + 2, 1, n, centralized=True, share_params=False),
        ...                          in_keys=[("agents", "observation"), ("agents", "action")],
        ...                          out_keys=[("agents", "state_action_value")])
        >>> stock_loss = MADDPGLoss(policy, q_values, gamma=0.95)
        >>> stock_loss.n_agents
        3
        >>> stock_loss.value_loss(batch, agent=1)[1].shape
        torch.Size([32])
        >>> stock_loss.actor_loss(batch, agent=1).shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (set with :meth:`set_keys`).

        Attributes:
            observation: per-agent observations ``[*B, N, obs_dim]``; the next ones are read at
                ``("next", observation)``. Read by the project's modules; other networks read their own
                ``in_keys`` (and the same keys under ``"next"``). Defaults to ``("agents", "observation")``.
            action: per-agent actions ``[*B, N, action_dim]``, written by the actor and read by the critic.
                Defaults to ``("agents", "action")``.
            reward: per-agent rewards, read at ``("next", reward)``, ``[*B, N, 1]``.
                Defaults to ``("agents", "reward")``.
            done: read by nothing: ``done`` includes truncation, which must bootstrap. Kept for the TorchRL
                key interface. Defaults to ``"done"``.
            terminated: terminal flag, read at ``("next", terminated)``, ``[*B, 1]`` (or per agent
                ``[*B, N, 1]``). Defaults to ``"terminated"``.
            priority: where :meth:`forward` writes ``|δ|``, ``[*B, N]``. Defaults to ``"td_error"``.
            priority_weight: importance weights ``[*B]`` of a prioritized sampler.
                Defaults to ``"priority_weight"``.
            state_action_value: where a critic other than the project's writes ``Q`` ``[*B, N, 1]``.
                Defaults to ``("agents", "state_action_value")``.
            param: where an actor other than the project's writes its pre-squash output ``[*B, N, action_dim]``
                (regularized with ``actor_regularization``). Defaults to ``("agents", "param")``.
        """

        observation: NestedKey = ("agents", "observation")
        action: NestedKey = ("agents", "action")
        reward: NestedKey = ("agents", "reward")
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"
        state_action_value: NestedKey = ("agents", "state_action_value")
        param: NestedKey = ("agents", "param")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    out_keys = [
        "loss_value",
        "loss_actor",
        "value_loss_per_agent",
        "actor_loss_per_agent",
        "pred_value",
        "target_value",
    ]

    actor_network: TensorDictModuleBase
    value_network: TensorDictModuleBase
    actor_network_params: TensorDictParams
    value_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModuleBase,
        value_network: TensorDictModuleBase,
        *,
        gamma: float = MADDPGConfig.gamma,
        actor_regularization: float = MADDPGConfig.actor_regularization,
        use_prioritized_weights: bool | str = "auto",
        n_agents: int | None = None,
    ) -> None:
        for name, network in (("actor_network", actor_network), ("value_network", value_network)):
            if not isinstance(network, TensorDictModuleBase):
                raise TypeError(
                    f"{name} must be a TensorDictModule or TensorDictSequential, got {type(network).__name__}"
                )
        if use_prioritized_weights not in (True, False, "auto"):
            raise ValueError(f"use_prioritized_weights must be True, False or 'auto', got {use_prioritized_weights!r}")
        if actor_regularization < 0:
            raise ValueError(f"actor_regularization must be non-negative, got {actor_regularization!r}")
        project = project_modules(actor_network, value_network)
        n_agents = _resolve_n_agents(n_agents, actor_network, value_network)
        super().__init__()
        self.gamma = _check_gamma(gamma)
        self.actor_regularization = float(actor_regularization)
        self.use_prioritized_weights = use_prioritized_weights
        self.n_agents = n_agents
        self.convert_to_functional(actor_network, "actor_network", create_target_params=True)
        self.convert_to_functional(value_network, "value_network", create_target_params=True)
        # The loss calls its networks directly (only target / detached evaluations swap parameters in). Their
        # parameters already are the objects held in *_params; binding the buffers too (action bounds, agent ids)
        # lets .to(), dtype casts and load_state_dict reach the networks through *_params.
        self.actor_network_params.to_module(self.actor_network)
        self.value_network_params.to_module(self.value_network)
        # a plain attribute (not a submodule): the parameters it reaches are already owned by the *_params above
        self.__dict__["_agent_nets"] = _evaluator(
            self, LossKeys.from_tensor_keys(self.tensor_keys), actor_network, value_network, project, n_agents
        )
        self._in_keys = None
        self._set_derived_keys()

    @property
    def uses_agentwise_networks(self) -> bool:
        """Whether the loss runs the project's per-agent networks one agent at a time (the fast path)."""
        return isinstance(self._agent_nets, AgentwiseNetworks)

    @property
    def uses_set_networks(self) -> bool:
        """Whether the loss evaluates one agent's row of the project's shared set networks (their fast path)."""
        return isinstance(self._agent_nets, SetNetworks)

    # ------------------------------------------------------------------ keys
    def _forward_value_estimator_keys(self, **kwargs: Any) -> None:
        self._set_derived_keys()

    def _set_derived_keys(self) -> None:
        # one keys object, shared with the evaluator, rebuilt on every set_keys
        self._keys = self._agent_nets.keys = LossKeys.from_tensor_keys(self.tensor_keys)
        network_keys = self._agent_nets.network_in_keys()
        keys = self._keys
        next_keys = [unravel_key(("next", key)) for key in network_keys if key != keys.action]
        in_keys = [*network_keys, *next_keys, keys.next_reward, keys.next_terminated]
        if self.use_prioritized_weights:
            in_keys.append(keys.priority_weight)
        self._in_keys = in_keys

    @property
    def loss_keys(self) -> LossKeys:
        """The loss's tensordict keys, unravelled (next-step keys under ``"next"``); rebuilt by ``set_keys``."""
        return self._keys

    @property
    def in_keys(self) -> list[NestedKey]:
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values: list[NestedKey]) -> None:
        self._in_keys = values

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams: Any) -> MADDPGLoss:
        """Sets the one-step TD(0) target's ``gamma``; the target is computed by the loss itself.

        Args:
            value_type: only ``ValueEstimators.TD0`` (or ``None``) is supported.
            **hyperparams: ``gamma`` (``device`` is accepted and ignored).
        """
        if value_type not in (None, ValueEstimators.TD0):
            raise NotImplementedError(f"MADDPGLoss only supports the TD0 target, got value_type={value_type!r}")
        unknown = set(hyperparams) - {"gamma", "device"}
        if unknown:
            raise TypeError(f"unknown value estimator hyperparameters {sorted(unknown)}; only 'gamma' is accepted")
        if "gamma" in hyperparams:
            self.gamma = _check_gamma(hyperparams["gamma"])
        self.value_type = ValueEstimators.TD0
        return self

    # ------------------------------------------------------- parameter groups
    def actor_params(self, agent: int) -> list[nn.Parameter]:
        """Actor ``agent``'s parameters, one optimizer / grad-norm group per agent.

        The project's modules: agent ``agent``'s own tensors (the same for every agent with parameter sharing).
        Other networks: every parameter of the actor network, whatever ``agent`` (their tensors are stacked
        over agents; ``actor_loss(batch, agent)`` gives zero gradient outside agent ``agent``'s slice).
        """
        self._check_agent(agent)
        return self._agent_nets.actor_params(agent)

    def critic_params(self, agent: int) -> list[nn.Parameter]:
        """Critic ``agent``'s parameters, one optimizer / grad-norm group per agent (as :meth:`actor_params`)."""
        self._check_agent(agent)
        return self._agent_nets.critic_params(agent)

    def agent_target_params(self) -> dict[str, list[list[torch.Tensor]]]:
        """Each agent's target tensors, ``{"actor": [agent][position], "critic": ...}``, in the order of
        :meth:`actor_params` / :meth:`critic_params`: the project's per-agent networks only.

        Raises:
            TypeError: for other networks, whose agents share (slices of) tensors.
        """
        if not self.uses_agentwise_networks:
            raise TypeError("agent_target_params needs the project's per-agent networks (TanhBoundedActor and "
                            "CentralizedCritic); other networks' agents share tensors")
        return self._agent_nets.target_params()

    # ---------------------------------------------------------------- losses
    def target_next_action(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Target actions ``μ'_j(o'_j)`` of all agents, ``[*B, N, action_dim]``, without gradient."""
        return self._agent_nets.target_next_action(tensordict)

    def value_loss(
        self,
        tensordict: TensorDictBase,
        agent: int,
        *,
        next_action: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Critic ``agent``'s weighted TD loss, eq. (11).

        Args:
            tensordict: a sampled batch (see the class docstring for keys).
            agent: agent index.
            next_action: target actions from :meth:`target_next_action` for this batch; computed if ``None``.

        Returns:
            ``(loss, abs_td_error)``: the scalar loss and ``|δ|`` of shape ``[*B]`` (detached), the priority
            of each transition for critic ``agent``.
        """
        self._check_agent(agent)
        loss, abs_td_error, _, _ = self._value_loss(tensordict, agent, next_action)
        return loss, abs_td_error

    def _value_loss(
        self, tensordict: TensorDictBase, agent: int, next_action: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        nets = self._agent_nets
        reward = tensordict.get(self._keys.next_reward)[..., agent, :]
        terminated = tensordict.get(self._keys.next_terminated)
        if terminated.dtype != torch.bool:
            terminated = terminated.bool()
        if terminated.ndim == reward.ndim + 1:  # per-agent flags [*B, N, 1]
            terminated = terminated[..., agent, :]
        with torch.no_grad():
            if next_action is None:
                next_action = nets.target_next_action(tensordict, agent)
            target = td_target(reward, nets.target_value(tensordict, next_action, agent), terminated, self.gamma)
        q = nets.value(tensordict, tensordict.get(self._keys.action), agent)
        loss, abs_td_error = critic_loss(q, target, self._priority_weight(tensordict, q.shape[:-1], q.dtype))
        return loss, abs_td_error, q.detach(), target

    def actor_loss(self, tensordict: TensorDictBase, agent: int) -> torch.Tensor:
        """Actor ``agent``'s deterministic policy-gradient loss, eq. (7) (plus the openai/maddpg regularizer)."""
        self._check_agent(agent)
        return self._actor_loss(tensordict, agent)

    def _actor_loss(self, tensordict: TensorDictBase, agent: int) -> torch.Tensor:
        nets = self._agent_nets
        action = tensordict.get(self._keys.action).detach()
        policy_action, param = nets.policy_action(tensordict, agent)
        if self.actor_regularization and param is None:
            raise KeyError(
                f"actor_regularization={self.actor_regularization} squares the actor's pre-squash output, but "
                f"actor_network writes no {self._keys.param!r}; set_keys(param=...) or actor_regularization=0"
            )
        own = torch.arange(self.n_agents, device=action.device).eq(agent).unsqueeze(-1)  # agent's one-hot [N, 1]
        q = nets.value(tensordict, with_own_action(action, policy_action, own), agent, detach_params=True)
        return actor_loss(q, param, self.actor_regularization)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """All agents' losses from one shared batch; writes ``|δ|`` ``[*B, N]`` to ``tensordict[priority]``.

        Returns:
            A TensorDict with ``loss_value`` and ``loss_actor`` (sums over agents), ``value_loss_per_agent``
            and ``actor_loss_per_agent`` (``[N]``, detached), and ``pred_value`` / ``target_value`` (batch
            means, detached).
        """
        next_action = self._agent_nets.target_next_action(tensordict)
        value_losses, abs_td_errors, preds, targets, actor_losses = [], [], [], [], []
        for agent in range(self.n_agents):
            value_loss, abs_td_error, pred, target = self._value_loss(tensordict, agent, next_action)
            value_losses.append(value_loss)
            abs_td_errors.append(abs_td_error)
            preds.append(pred)
            targets.append(target)
            actor_losses.append(self._actor_loss(tensordict, agent))
        tensordict.set(self._keys.priority, torch.stack(abs_td_errors, dim=-1))
        value_losses, actor_losses = torch.stack(value_losses), torch.stack(actor_losses)
        return TensorDict(
            {
                "loss_value": value_losses.sum(),
                "loss_actor": actor_losses.sum(),
                "value_loss_per_agent": value_losses.detach(),
                "actor_loss_per_agent": actor_losses.detach(),
                "pred_value": torch.stack(preds).mean(),
                "target_value": torch.stack(targets).mean(),
            },
            batch_size=[],
        )

    # --------------------------------------------------------------- helpers
    def _priority_weight(
        self, tensordict: TensorDictBase, shape: torch.Size, dtype: torch.dtype
    ) -> torch.Tensor | None:
        """The batch's importance weights of ``shape`` ``[*B]``, ``None`` when unweighted."""
        if not self.use_prioritized_weights:
            return None
        weight = tensordict.get(self._keys.priority_weight, None)
        if weight is None:
            if self.use_prioritized_weights is True:
                raise KeyError(f"use_prioritized_weights=True but the batch has no {self._keys.priority_weight!r}")
            return None
        if weight.numel() != shape.numel():
            raise ValueError(
                f"{self._keys.priority_weight!r} must hold one weight per transition, shape {tuple(shape)}, "
                f"got {tuple(weight.shape)}"
            )
        return weight.reshape(shape).to(dtype)

    def _check_agent(self, agent: int) -> None:
        if not isinstance(agent, int) or not 0 <= agent < self.n_agents:
            raise ValueError(f"agent must be an int in [0, {self.n_agents}), got {agent!r}")

    def __deepcopy__(self, memo: dict[int, Any]) -> MADDPGLoss:
        """A copy whose networks run on the copy's parameters.

        TensorDicts deep-copy as clones (outside ``memo``), so a plain deep copy would leave the copied networks
        holding parameters that the copied ``*_params`` (what optimizers and ``SoftUpdate`` see) do not.
        """
        copied = type(self).__new__(type(self))
        memo[id(self)] = copied
        copied.__setstate__(copy.deepcopy(self.__dict__, memo))
        copied.actor_network_params.to_module(copied.actor_network)
        copied.value_network_params.to_module(copied.value_network)
        copied._erase_cache()
        return copied

    def load_state_dict(self, state_dict: Mapping[str, Any], *args: Any, **kwargs: Any) -> Any:
        # assign=True may replace the target tensors that the agentwise evaluator caches
        out = super().load_state_dict(state_dict, *args, **kwargs)
        self._erase_cache()
        return out

    def _erase_cache(self) -> None:
        # LossModule calls this on .to() / dtype casts; the evaluator's per-agent target lists go with its own
        super()._erase_cache()
        evaluator = self.__dict__.get("_agent_nets")
        if evaluator is not None:
            evaluator.clear_cache()


def _evaluator(
    loss: MADDPGLoss, keys: LossKeys, actor_network: nn.Module, value_network: nn.Module, project: tuple | None,
    n_agents: int,
) -> AgentwiseNetworks | SetNetworks | TensorDictNetworks:
    """The fastest evaluator that fits the networks: per-agent MLPs, shared set networks (with a pooled or a local
    critic), or any TensorDictModule."""
    if project is not None:
        return AgentwiseNetworks(loss, keys, *project)
    local = project_local_modules(actor_network, value_network)
    if local is not None:
        return LocalNetworks(loss, keys, *local)
    sets = project_set_modules(actor_network, value_network)
    return SetNetworks(loss, keys, *sets) if sets is not None else TensorDictNetworks(loss, keys, n_agents)


def _resolve_n_agents(
    n_agents: int | None, actor_network: TensorDictModuleBase, value_network: TensorDictModuleBase
) -> int:
    """The number of agents: ``n_agents`` if given, checked against what the networks declare."""
    declared = {"n_agents": n_agents, "actor_network": find_n_agents(actor_network),
                "value_network": find_n_agents(value_network)}
    known = {name: value for name, value in declared.items() if value is not None}
    if len(set(known.values())) > 1:
        raise ValueError(f"the number of agents disagrees: {known}")
    if not known:
        raise ValueError("no submodule of the networks declares n_agents; pass MADDPGLoss(..., n_agents=N)")
    value = next(iter(known.values()))
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"n_agents must be a positive int, got {value!r}")
    return value


def _check_gamma(gamma: float) -> float:
    if not 0.0 <= float(gamma) <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
    return float(gamma)
