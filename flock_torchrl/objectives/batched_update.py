"""All agents' critic and actor steps of one MADDPG update round as one batched computation.

In Algorithm 1, agent ``i``'s critic and actor steps read only agent ``i``'s networks, the target networks
(which change only at the soft update after the round) and agent ``i``'s batch. The ``N`` steps of a round are
therefore independent, and :class:`BatchedMADDPGUpdate` runs them together: each layer's weights of the ``N``
agents form one ``[N, out, in]`` tensor, every matrix product is a ``bmm`` over agents, and gradient-norm
clipping and the Adam steps act on the stacked tensors. The arithmetic per agent is the sequential one; the
gradients are written out (:class:`~flock_torchrl.objectives.stacked_mlp.StackedMLP`) rather than recorded by
autograd, into buffers kept from round to round.

The per-agent modules and optimizers stay the source of truth: their parameters, target parameters and Adam
moments are kept as views into the stacked tensors (``tensor.data = stack[i]``), so checkpoints,
``SoftUpdate``, the collection actor and the sequential path read and write the same memory. Before every round
the views are checked, and rebuilt from the per-agent tensors when something replaced them (an optimizer's
``load_state_dict``, a device or dtype cast).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.utils import unravel_key
from torch import nn
from torch.optim.adam import adam as functional_adam

from flock_torchrl.modules.actors import TanhBoundedActor
from flock_torchrl.modules.critics import CentralizedCritic
from flock_torchrl.modules.mlp import PerAgentMLP
from flock_torchrl.objectives.maddpg import MADDPGLoss
from flock_torchrl.objectives.optimizers import MADDPGOptimizers
from flock_torchrl.objectives.stacked_mlp import StackedMLP, Workspace, linear

__all__ = ["BatchedMADDPGUpdate", "RoundResult"]

# torch.nn.utils.clip_grad_norm_ divides by (norm + 1e-6); the same constant keeps the two paths equal
_CLIP_EPS = 1e-6


class RoundResult(NamedTuple):
    """What one batched round returns, per agent (all detached).

    Attributes:
        value_loss: critic losses ``[N]`` (before the critic steps).
        actor_loss: actor losses ``[N]`` (after the critic steps, before the actor steps).
        abs_td_error: ``|δ|`` of each agent's batch ``[N, K]``, before the critic steps (the priorities).
        critic_grad_norm: critic gradient norms before clipping ``[N]`` (zeros when clipping is off).
        actor_grad_norm: actor gradient norms before clipping ``[N]`` (zeros when clipping is off).
    """

    value_loss: torch.Tensor
    actor_loss: torch.Tensor
    abs_td_error: torch.Tensor
    critic_grad_norm: torch.Tensor
    actor_grad_norm: torch.Tensor


class _StackedNetworks:
    """One kind of network (the actors or the critics) of ``N`` agents, stacked over agents.

    Holds, per parameter position ``l`` of the agents' networks, ``params[l]`` ``[N, *shape]``, the target
    ``targets[l]`` and Adam's ``exp_avgs[l]`` / ``exp_avg_sqs[l]``; the per-agent tensors are views into these
    stacks. Adam's step counts stay per agent (all equal: every agent is stepped once a round).
    """

    def __init__(
        self,
        mlp: PerAgentMLP,
        agent_params: list[list[nn.Parameter]],
        agent_targets: list[list[torch.Tensor]],
        optimizers: list[torch.optim.Optimizer],
    ) -> None:
        self.mlp = StackedMLP(list(mlp.network(0)))
        self.first_layer_size = self.mlp.first_layer_size
        self.agent_params = agent_params
        self.agent_targets = agent_targets
        self.optimizers = optimizers
        self.n_agents = len(agent_params)
        self._pointers: list[int] = []
        self.sync()

    # ------------------------------------------------------------------ views
    def _agent_tensors(self) -> list[list[torch.Tensor]]:
        """The per-agent tensors, grouped as [params, targets, exp_avgs, exp_avg_sqs][agent][position]."""
        states = [[self.optimizers[i].state[p] for p in params] for i, params in enumerate(self.agent_params)]
        return [
            [list(params) for params in self.agent_params],
            [list(targets) for targets in self.agent_targets],
            [[s["exp_avg"] for s in agent] for agent in states],
            [[s["exp_avg_sq"] for s in agent] for agent in states],
        ]

    def in_sync(self) -> bool:
        """Whether every per-agent tensor still is its view into the stacks."""
        try:
            groups = self._agent_tensors()
        except KeyError:  # an optimizer state was cleared
            return False
        pointers = [t.data_ptr() for group in groups for agent in group for t in agent]
        return pointers == self._pointers

    def sync(self) -> None:
        """Rebuilds the stacks from the per-agent tensors if any of them is no longer a view into them."""
        if self._pointers and self.in_sync():
            return
        self._init_optimizer_states()
        groups = self._agent_tensors()
        stacks = []
        for group in groups:
            per_position = list(zip(*group, strict=True))
            stack = [torch.stack([t.detach() for t in tensors]) for tensors in per_position]
            for tensors, stacked in zip(per_position, stack, strict=True):
                for agent, tensor in enumerate(tensors):
                    tensor.data = stacked[agent]
            stacks.append(stack)
        self.params, self.targets, self.exp_avgs, self.exp_avg_sqs = stacks
        self._check_common_steps()
        self._pointers = [t.data_ptr() for group in groups for agent in group for t in agent]

    def _init_optimizer_states(self) -> None:
        """Creates Adam's zero state (as ``torch.optim.Adam`` does lazily) for parameters not stepped yet."""
        for optimizer, params in zip(self.optimizers, self.agent_params, strict=True):
            group = optimizer.param_groups[0]
            on_device = group["fused"] or group["capturable"]
            for p in params:
                state = optimizer.state[p]
                if len(state) == 0:
                    # the dtype and device torch.optim.Adam gives its step count
                    wide = torch.get_default_dtype() == torch.float64 and not group["fused"]
                    dtype = torch.float64 if wide else torch.float32
                    state["step"] = torch.zeros((), dtype=dtype, device=p.device if on_device else "cpu")
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)

    def _check_common_steps(self) -> None:
        steps = {float(s) for agent in self._agent_steps() for s in agent}
        if len(steps) != 1:
            raise ValueError(f"the batched update needs every agent at the same Adam step count, got {sorted(steps)}")

    def _agent_steps(self) -> list[list[torch.Tensor]]:
        """Each agent's Adam step counts, one per parameter (all equal: every agent is stepped once a round)."""
        return [[self.optimizers[i].state[p]["step"] for p in params] for i, params in enumerate(self.agent_params)]

    # ---------------------------------------------------------------- forward
    def forward(
        self, inputs: torch.Tensor, params: Sequence[torch.Tensor], *, workspace: Workspace | None = None,
        name: str = "",
    ) -> torch.Tensor:
        """Agent ``n``'s network on ``inputs[n]`` for every ``n``: ``[N, B, in]`` to ``[N, B, out]`` (see
        :meth:`StackedMLP.forward`)."""
        return self.mlp.forward(inputs, params, workspace=workspace, name=name)[0]

    # -------------------------------------------------------------- optimizing
    def clip_(self, grads: list[torch.Tensor], max_norm: float | None) -> torch.Tensor:
        """Clips each agent's gradient to L2 norm ``max_norm`` in place; returns the norms before clipping ``[N]``."""
        if max_norm is None:
            return torch.zeros(self.n_agents, device=grads[0].device)
        norms = torch.linalg.vector_norm(
            torch.stack([torch.linalg.vector_norm(g.flatten(1), dim=1) for g in grads], dim=1), dim=1
        )
        scale = (max_norm / (norms + _CLIP_EPS)).clamp(max=1.0)
        for g in grads:
            g.mul_(scale.view(-1, *([1] * (g.ndim - 1))))
        return norms

    def adam_step(self, grads: list[torch.Tensor]) -> None:
        """One Adam step of every agent's network, with agent 0's optimizer settings (all agents share them)."""
        group = self.optimizers[0].param_groups[0]
        beta1, beta2 = group["betas"]
        first, *others = self._agent_steps()  # Adam increments agent 0's counts; the others follow
        with torch.no_grad():
            functional_adam(
                self.params, grads, self.exp_avgs, self.exp_avg_sqs, [], first,
                foreach=group["foreach"], capturable=group["capturable"], differentiable=False,
                fused=group["fused"], decoupled_weight_decay=group.get("decoupled_weight_decay", False),
                amsgrad=False, beta1=beta1, beta2=beta2, lr=group["lr"], weight_decay=group["weight_decay"],
                eps=group["eps"], maximize=group["maximize"],
            )
            if others:
                torch._foreach_add_([step for agent in others for step in agent], 1.0)


class BatchedMADDPGUpdate:
    """Algorithm 1's per-agent critic and actor steps for all ``N`` agents at once, each on its own batch.

    For agent ``i`` and batch ``b_i`` (stacked ``[N, K]``), in this order and with the math of
    :meth:`MADDPGLoss.value_loss` / :meth:`MADDPGLoss.actor_loss` and :class:`MADDPGOptimizers`:

    1. ``|δ_i|`` and the (priority-weighted) critic loss of critic ``i`` on ``b_i``, targets from the target
       networks;
    2. critic ``i``'s gradient, clipped to ``max_grad_norm`` (per agent), and its Adam step;
    3. actor ``i``'s loss through the *stepped* critic ``i`` (only ``a_i`` replaced by ``μ_i(o_i)``, plus the
       pre-``tanh`` regularizer), its clipped gradient and Adam step.

    Every agent's computation is independent of the others', so the result equals ``N`` sequential steps on
    the same batches (up to float rounding). What differs from sequential Algorithm 1 is only the caller's
    sampling: all ``N`` batches are drawn before any priority update, so agent ``i + 1``'s batch no longer sees
    agent ``i``'s new priorities.

    Requires separate per-agent networks (no parameter sharing: a shared network is stepped ``N`` times a round)
    made of ``nn.Linear`` and parameter-free layers, and ``torch.optim.Adam`` (or ``AdamW``) without
    ``amsgrad``, one parameter group per agent with the same settings.

    Args:
        loss: the MADDPG loss (its actor must be a :class:`TanhBoundedActor`, its critic a
            :class:`CentralizedCritic`).
        optimizers: the per-agent optimizers of ``loss``; their learning rates (e.g. ``set_lr_scale``) and
            clipping are used.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
        >>> from flock_torchrl.objectives import BatchedMADDPGUpdate, MADDPGLoss, MADDPGOptimizers
        >>> n, k, obs_dim = 3, 16, 8
        >>> loss = MADDPGLoss(make_maddpg_actor(Bounded(-1.0, 1.0, shape=(n, 2)), obs_dim),
        ...                   make_maddpg_critic(n, obs_dim, 2))
        >>> update = BatchedMADDPGUpdate(loss, MADDPGOptimizers(loss))
        >>> def batch():
        ...     return TensorDict({
        ...         ("agents", "observation"): torch.randn(k, n, obs_dim), ("agents", "action"): torch.zeros(k, n, 2),
        ...         ("next", "agents", "observation"): torch.randn(k, n, obs_dim),
        ...         ("next", "agents", "reward"): torch.randn(k, n, 1),
        ...         ("next", "terminated"): torch.zeros(k, 1, dtype=torch.bool)}, [k])
        >>> result = update.step([batch() for _ in range(n)])
        >>> result.abs_td_error.shape, result.value_loss.shape
        (torch.Size([3, 16]), torch.Size([3]))
    """

    def __init__(self, loss: MADDPGLoss, optimizers: MADDPGOptimizers) -> None:
        if not isinstance(loss, MADDPGLoss):
            raise TypeError(f"loss must be a MADDPGLoss, got {type(loss).__name__}")
        if not isinstance(optimizers, MADDPGOptimizers):
            raise TypeError(f"optimizers must be MADDPGOptimizers, got {type(optimizers).__name__}")
        actor, critic = loss.actor_network.module, loss.value_network.module
        if not isinstance(actor, TanhBoundedActor) or not isinstance(critic, CentralizedCritic):
            raise TypeError(
                f"the batched update needs a TanhBoundedActor and a CentralizedCritic, got "
                f"{type(actor).__name__} and {type(critic).__name__}"
            )
        for name, mlp in (("actor", actor.mlp), ("critic", critic.mlp)):
            _check_mlp(name, mlp)
        for name, opts in (("actor", optimizers.actor), ("critic", optimizers.critic)):
            _check_optimizers(name, opts)
        self.loss, self.optimizers = loss, optimizers
        self.n_agents = loss.n_agents
        self.actor, self.critic = actor, critic
        self.actors = _StackedNetworks(
            actor.mlp, optimizers.actor_params,
            _targets(loss.actor_network_params, loss.target_actor_network_params, optimizers.actor_params),
            optimizers.actor,
        )
        self.critics = _StackedNetworks(
            critic.mlp, optimizers.critic_params,
            _targets(loss.value_network_params, loss.target_value_network_params, optimizers.critic_params),
            optimizers.critic,
        )
        self._workspace = Workspace()  # the round's intermediate tensors, reused from round to round
        keys = loss.tensor_keys
        self._keys = {
            "observation": unravel_key(keys.observation),
            "action": unravel_key(keys.action),
            "next_observation": unravel_key(("next", keys.observation)),
            "reward": unravel_key(("next", keys.reward)),
            "terminated": unravel_key(("next", keys.terminated)),
            "priority_weight": unravel_key(keys.priority_weight),
        }

    def step(self, batches: Sequence[TensorDictBase] | TensorDictBase) -> RoundResult:
        """Steps every agent's critic, then every agent's actor; agent ``i`` learns from ``batches[i]``.

        Args:
            batches: ``N`` sampled batches of ``K`` joint transitions each (the keys :class:`MADDPGLoss` reads),
                as a sequence or as one TensorDict ``[N, K]`` (e.g. from
                :func:`~flock_torchrl.replay.sample_per_agent`). The same batch object ``N`` times is one shared
                sample: its target actions are computed once.

        Returns:
            The per-agent losses, ``|δ|`` and gradient norms of the round (see :class:`RoundResult`).
        """
        if len(batches) != self.n_agents:
            raise ValueError(f"expected one batch per agent ({self.n_agents}), got {len(batches)}")
        self.actors.sync()
        self.critics.sync()
        max_norm = self.optimizers.max_grad_norm
        with torch.no_grad():  # the gradients are written out (StackedMLP.backward): no graph to record
            data = self._stack(batches)
            value_loss, abs_td_error, critic_grads = self._critic_losses(data)
            critic_grad_norm = self._step(self.critics, critic_grads, max_norm)
            actor_loss, actor_grads = self._actor_losses(data)
            actor_grad_norm = self._step(self.actors, actor_grads, max_norm)
        return RoundResult(value_loss, actor_loss, abs_td_error, critic_grad_norm, actor_grad_norm)

    # ----------------------------------------------------------------- losses
    def _stack(self, batches: Sequence[TensorDictBase] | TensorDictBase) -> dict[str, torch.Tensor | None]:
        shared = not isinstance(batches, TensorDictBase) and all(batch is batches[0] for batch in batches)
        data: dict[str, torch.Tensor | None] = {}
        for name, key in self._keys.items():
            if name == "priority_weight":
                continue
            if isinstance(batches, TensorDictBase):
                data[name] = batches.get(key)
            elif shared:
                value = batches[0].get(key)
                data[name] = value.expand(self.n_agents, *value.shape)
            else:
                data[name] = torch.stack([batch.get(key) for batch in batches])
        data["priority_weight"] = self._priority_weight(batches)
        data["shared"] = shared
        return data

    def _priority_weight(self, batches: Sequence[TensorDictBase] | TensorDictBase) -> torch.Tensor | None:
        mode, key = self.loss.use_prioritized_weights, self._keys["priority_weight"]
        if not mode:
            return None
        if isinstance(batches, TensorDictBase):
            weight = batches.get(key, None)
            if weight is None and mode is True:
                raise KeyError(f"use_prioritized_weights=True but the batches have no {key!r}")
            return None if weight is None else weight.reshape(batches.shape[:2])
        weights = [batch.get(key, None) for batch in batches]
        if any(w is None for w in weights):
            if mode is True:
                raise KeyError(f"use_prioritized_weights=True but a batch has no {key!r}")
            return None
        k = batches[0].numel()
        if any(w.numel() != k for w in weights):
            raise ValueError(f"{key!r} must hold one weight per transition ({k}), got {[w.numel() for w in weights]}")
        return torch.stack([w.reshape(k) for w in weights])

    def _critic_losses(self, data: dict) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """Critic losses ``[N]``, ``|δ|`` ``[N, K]`` and the losses' gradients for the stacked critic parameters."""
        next_obs = data["next_observation"]  # [N(batch), K, N(agent), obs]
        next_action = self._target_actions(next_obs, shared=data["shared"])
        next_joint = self._joint("next_joint", next_obs, next_action)
        next_q = self.critics.forward(next_joint, self.critics.targets, workspace=self._workspace, name="target_critic")
        reward = _own(data["reward"])  # agent i's reward in batch i: [N, K, 1]
        terminated = data["terminated"]
        if terminated.dtype != torch.bool:
            terminated = terminated.bool()
        if terminated.ndim == reward.ndim + 1:  # per-agent flags [N, K, N, 1]
            terminated = _own(terminated)
        target = torch.add(reward, next_q.masked_fill(terminated, 0.0), alpha=self.loss.gamma)
        data["joint"] = joint = self._joint("joint", data["observation"], data["action"])
        q, trace = self.critics.mlp.forward(joint, self.critics.params, workspace=self._workspace, name="critic")
        delta = q - target  # [N, K, 1]
        weight = data["priority_weight"]
        k = delta.shape[1]
        if weight is None:
            loss = delta.square().mean((1, 2))
            grad_q = delta * (2.0 / k)
        else:
            weight = weight.to(delta.dtype).unsqueeze(-1)
            loss = (weight * delta.square()).mean((1, 2))
            grad_q = weight * delta * (2.0 / k)  # d/dδ of mean_k w_k δ_k²
        grads, _ = self.critics.mlp.backward(trace, grad_q, workspace=self._workspace, name="critic_grad")
        return loss, delta.squeeze(-1).abs(), grads

    def _joint(self, name: str, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """:meth:`CentralizedCritic.joint_input` ``[N, K, N * (obs + act)]``, written into a workspace buffer."""
        shape = (*observation.shape[:-1], observation.shape[-1] + action.shape[-1])
        out = self._workspace.buffer(name, shape, observation)
        torch.cat([observation, action], -1, out=out)
        return out.flatten(-2)

    def _target_actions(self, next_obs: torch.Tensor, *, shared: bool) -> torch.Tensor:
        """Target actions ``μ'_j(o'_j)`` of every agent ``j`` in every batch: ``[N(batch), K, N(agent), act]``.

        One stacked evaluation of the ``N`` target actors per batch: all batches in one would hold ``N²K`` hidden
        rows, past what a CPU core's cache keeps, for no fewer operations. A shared sample is evaluated once.
        """
        if shared:
            action = self._squash(self._target_actor(next_obs[0]))
            return action.transpose(0, 1).expand(self.n_agents, *action.transpose(0, 1).shape)
        actions = [self._squash(self._target_actor(obs)) for obs in next_obs]
        return torch.stack(actions).transpose(1, 2)

    def _target_actor(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Every target actor on its agent's observations of one batch: ``[K, N, obs]`` to ``[N, K, act]``."""
        inputs = self._workspace.buffer("target_actor_input", (next_obs.shape[1], next_obs.shape[0], next_obs.shape[2]),
                                        next_obs)
        inputs.copy_(next_obs.transpose(0, 1))  # bmm reads a contiguous copy; this one is reused
        return self.actors.forward(inputs, self.actors.targets, workspace=self._workspace, name="target_actor")

    def _squash(self, param: torch.Tensor) -> torch.Tensor:
        """Agent ``n``'s bounds on ``param[n]``, as :meth:`TanhBoundedActor.squash`, for ``[N, B, act]``."""
        return self._squash_with_slope(param)[0]

    def _squash_with_slope(self, param: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(squash(param), d squash / d param)``, elementwise, for ``[N, B, act]``."""
        actor = self.actor
        scale, tanh = actor.scale.unsqueeze(1), torch.tanh(param)
        slope = scale * (1.0 - tanh.square())
        if actor._symmetric:
            return scale * tanh, slope
        low, high = actor.low.unsqueeze(1), actor.high.unsqueeze(1)
        unclamped = torch.addcmul(actor.loc.unsqueeze(1), scale, tanh)
        inside = (unclamped >= low) & (unclamped <= high)  # clamp passes the gradient within its bounds
        return torch.clamp(unclamped, low, high), slope * inside

    def _actor_losses(self, data: dict) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Actor losses ``[N]`` through the stepped critics and their gradients for the stacked actor parameters.

        Critic ``i`` reads the batch's joint input with only ``a_i`` replaced by ``μ_i(o_i)``. Its first layer is
        linear, so its output is computed as ``W x + b + W_i (μ_i(o_i) - a_i)`` with ``W_i`` the columns that read
        ``a_i``: the same value, and the gradient flows back through the ``[K, act]`` columns alone.
        """
        observation, action = data["observation"], data["action"]
        workspace = self._workspace
        param, actor_trace = self.actors.mlp.forward(  # [N, K, act]
            _own(observation), self.actors.params, workspace=workspace, name="actor"
        )
        critic_params = self.critics.params
        weight, bias = critic_params[0], critic_params[1] if self.critics.first_layer_size == 2 else None
        n, obs_dim = self.n_agents, self.critic.observation_dim
        # [N, hidden, N, obs + act] -> agent n's action columns of critic n: [N, hidden, act]
        own_columns = weight.view(n, weight.shape[1], n, -1).diagonal(dim1=0, dim2=2).permute(2, 0, 1)[..., obs_dim:]
        squashed, slope = self._squash_with_slope(param)
        change = squashed - _own(action)
        first = workspace.buffer("actor_first", (*change.shape[:-1], weight.shape[1]), change)
        linear(data["joint"], weight, bias, out=first).baddbmm_(change, own_columns.transpose(1, 2))
        q, critic_trace = self.critics.mlp.forward(
            data["joint"], critic_params, first_layer_output=first, workspace=workspace, name="actor_critic"
        )
        k = q.shape[1]
        loss = -q.mean((1, 2))
        _, grad_first = self.critics.mlp.backward(
            critic_trace, torch.full_like(q, -1.0 / (k * q.shape[2])), param_grads=False, input_grad=True,
            workspace=workspace, name="actor_critic_grad",
        )
        # as (W_i^T g^T)^T: a product with 2 output columns is ~5x slower on this layout
        grad_param = torch.bmm(own_columns.transpose(1, 2).contiguous(), grad_first.transpose(1, 2)).transpose(1, 2)
        grad_param = grad_param * slope
        regularization = self.loss.actor_regularization
        if regularization:
            loss = loss + regularization * param.square().mean((1, 2))
            grad_param = grad_param + param * (2.0 * regularization / (k * param.shape[2]))
        grads, _ = self.actors.mlp.backward(actor_trace, grad_param, workspace=workspace, name="actor_grad")
        return loss, grads

    def _step(self, networks: _StackedNetworks, grads: list[torch.Tensor], max_norm: float | None) -> torch.Tensor:
        norms = networks.clip_(grads, max_norm)
        networks.adam_step(grads)
        return norms


def _own(tensor: torch.Tensor) -> torch.Tensor:
    """``tensor[n, :, n]`` for every ``n`` (agent ``n``'s entries of batch ``n``), as a view: ``[N, K, N, *F]`` to
    ``[N, K, *F]``."""
    return tensor.diagonal(dim1=0, dim2=2).movedim(-1, 0)


def _targets(
    params: TensorDictBase, target_params: TensorDictBase, agent_params: list[list[nn.Parameter]]
) -> list[list[torch.Tensor]]:
    """For each agent, the target tensors that mirror its parameters, matched by parameter key."""
    key_of = {id(value): key for key, value in params.items(True, True)}
    return [[target_params.get(key_of[id(p)]) for p in agent] for agent in agent_params]


def _check_mlp(name: str, mlp: PerAgentMLP) -> None:
    if mlp.share_params or mlp.agent_id:
        raise ValueError(
            f"the batched update needs separate {name} networks per agent without agent ids, got "
            f"share_params={mlp.share_params} agent_id={mlp.agent_id}; use the sequential update"
        )
    if not isinstance(mlp.network(0)[0], nn.Linear):
        raise ValueError(f"the batched update needs networks that start with a Linear layer, got {mlp.network(0)[0]!r} "
                         f"in the {name}; use the sequential update")
    for layer in mlp.network(0):
        parametrized = next(layer.parameters(), None) is not None or next(layer.buffers(), None) is not None
        if parametrized and not isinstance(layer, nn.Linear):
            raise ValueError(f"the batched update evaluates Linear and parameter-free layers only, got {layer!r} "
                             f"in the {name}; use the sequential update")


def _check_optimizers(name: str, optimizers: list[torch.optim.Optimizer]) -> None:
    settings = []
    for optimizer in optimizers:
        if not isinstance(optimizer, torch.optim.Adam) or len(optimizer.param_groups) != 1:
            raise ValueError(f"the batched update steps torch.optim.Adam with one parameter group, got "
                             f"{type(optimizer).__name__} for the {name}s; use the sequential update")
        group = optimizer.param_groups[0]
        if group["amsgrad"] or group["differentiable"]:
            raise ValueError(f"the batched update does not implement Adam's amsgrad or differentiable modes "
                             f"(the {name}s' optimizer); use the sequential update")
        settings.append({k: v for k, v in group.items() if k != "params"})
    if any(s != settings[0] for s in settings):
        raise ValueError(f"the batched update needs the same optimizer settings for every {name}, got {settings}")
