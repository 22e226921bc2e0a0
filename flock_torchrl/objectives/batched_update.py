"""All agents' critic and actor steps of one MADDPG update round as one batched computation.

In Algorithm 1, agent ``i``'s critic and actor steps read only agent ``i``'s networks, the target networks
(which change only at the soft update after the round) and agent ``i``'s batch. The ``N`` steps of a round are
therefore independent, and :class:`BatchedMADDPGUpdate` runs them together: each layer's weights of the ``N``
agents are stacked into one ``[N, out, in]`` tensor and every matrix product is a ``bmm`` over agents.

The loss is the sequential path's: the functions of :mod:`~flock_torchrl.objectives.functional`
(:func:`td_target`, :func:`critic_loss`, :func:`actor_loss`) on the ``N`` agents' stacked values, and autograd
for every derivative of the loss. Each agent's gradient is then clipped by its own norm and its own optimizer
steps (:meth:`MADDPGOptimizers.step_stacked`). The per-agent parameters, targets and optimizer states stay the
only state: they are stacked (copied) at every round and written only by their optimizers, so checkpoints,
``SoftUpdate``, the collection actor and the sequential path are untouched and a resumed run needs nothing.

Written by hand, each where a same-run measurement showed it worth >= 1.2x the autograd form it replaces
(``python benchmarks/bench_maddpg_update.py --pieces`` times the round with each replaced):

* the networks' backward: :class:`~flock_torchrl.objectives.stacked_mlp.StackedMLP`, one autograd node;
* the actor loss's critic input: through the first layer's columns that read ``a_i``
  (:meth:`BatchedMADDPGUpdate._first_layer_with_own_action`), and the gradient of that product
  (:class:`_AddProduct`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from torch import nn

from flock_torchrl.modules.actors import TanhBoundedActor
from flock_torchrl.modules.critics import CentralizedCritic
from flock_torchrl.modules.mlp import PerAgentMLP
from flock_torchrl.objectives.functional import actor_loss, critic_loss, td_target
from flock_torchrl.objectives.maddpg import MADDPGLoss
from flock_torchrl.objectives.optimizers import MADDPGOptimizers
from flock_torchrl.objectives.stacked_mlp import StackedMLP, Workspace, linear

__all__ = ["BatchedMADDPGUpdate", "RoundResult"]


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


class BatchedMADDPGUpdate:
    """Algorithm 1's per-agent critic and actor steps for all ``N`` agents at once, each on its own batch.

    For agent ``i`` and batch ``b_i`` (stacked ``[N, K]``), in this order and with the math of
    :meth:`MADDPGLoss.value_loss` / :meth:`MADDPGLoss.actor_loss` and :class:`MADDPGOptimizers`:

    1. ``|δ_i|`` and the (priority-weighted) critic loss of critic ``i`` on ``b_i``, targets from the target
       networks;
    2. critic ``i``'s gradient, clipped to ``max_grad_norm`` (per agent), and its optimizer step;
    3. actor ``i``'s loss through the *stepped* critic ``i`` (only ``a_i`` replaced by ``μ_i(o_i)``, plus the
       pre-``tanh`` regularizer), its clipped gradient and optimizer step.

    Every agent's computation is independent of the others', so the result equals ``N`` sequential steps on
    the same batches (up to float rounding). What differs from sequential Algorithm 1 is only the caller's
    sampling: all ``N`` batches are drawn before any priority update (see ``docs/replay.md``).

    Requires separate per-agent networks (no parameter sharing: a shared network is stepped ``N`` times a round,
    each step reading the previous one) made of ``nn.Linear`` and parameter-free layers, without agent ids.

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
        self.loss, self.optimizers = loss, optimizers
        self.n_agents = loss.n_agents
        self.actor, self.critic = actor, critic
        self.actor_mlp = StackedMLP(list(actor.mlp.network(0)))
        self.critic_mlp = StackedMLP(list(critic.mlp.network(0)))
        self._workspace = Workspace()  # the round's intermediate tensors, reused from round to round
        keys = loss.loss_keys
        self._keys = {
            "observation": keys.observation, "action": keys.action, "next_observation": keys.next_observation,
            "reward": keys.next_reward, "terminated": keys.next_terminated, "priority_weight": keys.priority_weight,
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
        data = self._stack(batches)
        value_loss, abs_td_error, grads = self._critic_gradients(data)
        critic_grad_norm = self.optimizers.step_stacked("critic", grads)
        actor_losses, grads = self._actor_gradients(data)
        actor_grad_norm = self.optimizers.step_stacked("actor", grads)
        return RoundResult(value_loss, actor_losses, abs_td_error, critic_grad_norm, actor_grad_norm)

    # ----------------------------------------------------------------- losses
    def _critic_gradients(self, data: dict) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, ...]]:
        """Critic losses ``[N]``, ``|δ|`` ``[N, K]`` and the losses' gradients for the stacked critic parameters."""
        with torch.no_grad():
            target = self._td_target(data)
            data["joint"] = self._joint("joint", data["observation"], data["action"], data["shared"])
        params = self._stacked("critic", self.optimizers.critic_params, requires_grad=True)
        value = self.critic_mlp(data["joint"], params, workspace=self._workspace, name="critic")
        loss, abs_td_error = critic_loss(value, target, data["priority_weight"], dim=-1)
        return loss.detach(), abs_td_error, torch.autograd.grad(loss.sum(), params)

    def _actor_gradients(self, data: dict) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """Actor losses ``[N]`` (through the stepped critics) and their gradients for the stacked actor parameters."""
        params = self._stacked("actor", self.optimizers.actor_params, requires_grad=True)
        loss = self._actor_loss(data, params)
        return loss.detach(), torch.autograd.grad(loss.sum(), params)
    def _td_target(self, data: dict) -> torch.Tensor:
        """Eq. (6) for agent ``i`` on batch ``i``: ``[N, K, 1]``."""
        next_observation = data["next_observation"]  # [N(batch), K, N(agent), obs], or [K, N, obs] when shared
        targets = self.loss.agent_target_params()
        actors = self._stacked("target_actor", targets["actor"])
        if data["shared"]:
            next_action = self._target_actions(next_observation, actors)
        else:
            next_action = torch.stack([self._target_actions(batch, actors) for batch in next_observation])
        next_joint = self._joint("next_joint", next_observation, next_action, data["shared"])
        critics = self._stacked("target_critic", targets["critic"])
        next_value, _ = self.critic_mlp.forward(next_joint, critics, workspace=self._workspace, name="target_critic")
        return td_target(data["own_reward"], next_value, data["own_terminated"], self.loss.gamma)

    def _target_actions(self, next_observation: torch.Tensor, actors: list[torch.Tensor]) -> torch.Tensor:
        """Every target actor on its agent's next observations of one batch: ``[K, N, obs]`` to ``[K, N, act]``.

        The stacked target actors into reused buffers (the sequential path's per-agent evaluation on the ``N``
        batches at once returns the same actions, but its fresh megabyte-sized outputs cost ~1.2 ms of page faults
        a round here), one batch at a time: all batches in one product would hold ``N²K`` hidden rows, past what a
        CPU core's cache keeps, for no fewer operations (not faster, measured).
        """
        # agent n's rows [K, obs] of the batch, a strided view that the batched product reads as it is
        param, _ = self.actor_mlp.forward(next_observation.transpose(0, 1), actors, workspace=self._workspace,
                                          name="target_actor")
        return self.actor.squash(param.transpose(0, 1))

    def _actor_loss(self, data: dict, params: list[torch.Tensor]) -> torch.Tensor:
        """Eq. (7) of every agent ``[N]``, through its stepped critic, differentiable in the actors' ``params``."""
        param = self.actor_mlp(data["own_observation"], params, workspace=self._workspace, name="actor")  # [N, K, act]
        own_action = self.actor.squash(param.transpose(0, 1)).transpose(0, 1)  # each agent's own bounds
        critics = self._stacked("critic", self.optimizers.critic_params)  # after the critic steps
        first = self._first_layer_with_own_action(data, critics, own_action)
        value = self.critic_mlp(None, critics, first_layer_output=first, workspace=self._workspace, name="actor_critic")
        return actor_loss(value, param, self.loss.actor_regularization, dim=(1, 2))

    def _first_layer_with_own_action(
        self, data: dict, critics: list[torch.Tensor], own_action: torch.Tensor
    ) -> torch.Tensor:
        """Critic ``i``'s first-layer output on batch ``i``'s joint input with ``a_i`` replaced by ``own_action[i]``.

        Hand-written (the sequential path builds the joint input with :func:`with_own_action`): the layer is
        linear, so its output is ``W x + b + W_i (μ_i(o_i) - a_i)`` with ``W_i`` the ``[hidden, act]`` columns of
        ``W`` that read ``a_i``. The same value, and autograd's gradient then flows back through ``W_i`` alone
        instead of through the whole ``[K, N * (obs + act)]`` joint input. Measured (``bench_maddpg_update.py
        --pieces``, 2026-12-22): the actor losses with their gradients 1.24x faster than through
        :func:`with_own_action` and the whole first layer with per-agent batches (1.26x with a shared one), the
        round 1.10x.
        """
        weight, bias = critics[0], critics[1] if self.critic_mlp.first_layer_size == 2 else None
        n, hidden = self.n_agents, weight.shape[1]
        # [N, hidden, N, obs + act] -> agent n's action columns of critic n: [N, hidden, act]
        own_columns = weight.view(n, hidden, n, -1).diagonal(dim1=0, dim2=2).permute(2, 0, 1)
        own_columns = own_columns[..., self.critic.observation_dim :]
        joint = data["joint"]
        with torch.no_grad():
            first = linear(joint, weight, bias, out=self._workspace.buffer("first", (*joint.shape[:-1], hidden), joint))
        return _AddProduct.apply(first.detach(), own_action - data["own_action"], own_columns)

    # ----------------------------------------------------------------- inputs
    def _stacked(
        self, name: str, agent_tensors: Sequence[Sequence[torch.Tensor]], *, requires_grad: bool = False
    ) -> list[torch.Tensor]:
        """The agents' tensors stacked per parameter position, ``[N, *shape]`` each (copies, in reused buffers)."""
        stacks = []
        with torch.no_grad():
            for position, tensors in enumerate(zip(*agent_tensors, strict=True)):
                out = self._workspace.buffer(f"params/{name}/{position}", (len(tensors), *tensors[0].shape), tensors[0])
                stacks.append(torch.stack(tensors, out=out))
        return [stack.detach().requires_grad_() for stack in stacks] if requires_grad else stacks

    def _joint(self, name: str, observation: torch.Tensor, action: torch.Tensor, shared: bool) -> torch.Tensor:
        """:meth:`CentralizedCritic.joint_input` ``[N, K, N * (obs + act)]``, written into a workspace buffer."""
        shape = (*observation.shape[:-1], observation.shape[-1] + action.shape[-1])
        out = self._workspace.buffer(name, shape, observation)
        torch.cat([observation, action], -1, out=out)
        out = out.flatten(-2)
        return out.expand(self.n_agents, *out.shape) if shared else out

    def _stack(self, batches: Sequence[TensorDictBase] | TensorDictBase) -> dict:
        """The batches' tensors ``[N, K, ...]`` (one ``[K, ...]`` for a shared sample) and agent ``i``'s entries
        of batch ``i`` (``own_*``, ``[N, K, ...]``)."""
        shared = not isinstance(batches, TensorDictBase) and all(batch is batches[0] for batch in batches)
        data: dict = {"shared": shared}
        for name, key in self._keys.items():
            if name == "priority_weight":
                continue
            if isinstance(batches, TensorDictBase):
                data[name] = batches.get(key)
            elif shared:
                data[name] = batches[0].get(key)
            else:
                data[name] = torch.stack([batch.get(key) for batch in batches])
        data["priority_weight"] = self._priority_weight(batches)
        terminated = data["terminated"]
        if terminated.dtype != torch.bool:
            terminated = terminated.bool()
        per_agent_flags = terminated.ndim == data["reward"].ndim  # [.., K, N, 1] rather than [.., K, 1]
        own = _shared_own if shared else _own
        for name in ("observation", "action", "reward"):
            data[f"own_{name}"] = own(data[name])
        if per_agent_flags:
            data["own_terminated"] = own(terminated)
        else:
            data["own_terminated"] = terminated.expand(self.n_agents, *terminated.shape) if shared else terminated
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


def _own(tensor: torch.Tensor) -> torch.Tensor:
    """``tensor[n, :, n]`` for every ``n`` (agent ``n``'s entries of batch ``n``), as a view: ``[N, K, N, *F]`` to
    ``[N, K, *F]``."""
    return tensor.diagonal(dim1=0, dim2=2).movedim(-1, 0)


def _shared_own(tensor: torch.Tensor) -> torch.Tensor:
    """Agent ``n``'s entries of the one shared batch, for every ``n``: ``[K, N, *F]`` to ``[N, K, *F]`` (a view)."""
    return tensor.movedim(1, 0)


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


class _AddProduct(torch.autograd.Function):
    """``out += x @ w^T`` in place (``out`` ``[N, B, H]``, ``x`` ``[N, B, a]``, ``w`` ``[N, H, a]``), differentiable
    in ``x`` only, its gradient computed as ``(w^T g^T)^T``: autograd's ``g @ w`` has ``a`` = 2 output columns,
    which MKL's batched gemm runs 4.5x slower (0.245 vs 0.054 ms at [3, 1024, 64] x [3, 64, 2]). Measured, the
    product's forward and backward: 0.19 vs 0.38 ms with autograd's in-place ``baddbmm_`` (2x; about 1% of a
    round, ``bench_maddpg_update.py --pieces``: ``autograd_product``)."""

    @staticmethod
    def forward(ctx, out: torch.Tensor, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        ctx.mark_dirty(out)
        ctx.w_t = w.transpose(1, 2).contiguous()
        return out.baddbmm_(x, w.transpose(1, 2))

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[None, torch.Tensor, None]:
        return None, torch.bmm(ctx.w_t, grad.transpose(1, 2)).transpose(1, 2), None
