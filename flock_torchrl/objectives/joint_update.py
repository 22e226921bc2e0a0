"""One step of a shared actor and a shared critic on every robot's rows of one batch (``update_mode=joint``).

With parameter sharing, Algorithm 1's round steps the one critic and the one actor N times, once per robot, each on
one robot's row of a sample. :class:`JointSharedUpdate` steps each once on all N rows: the critic on the mean over
robots of eq. (11)'s loss, the actor on the mean of eq. (7)'s. Every network then runs once per round on
``[batch, N]`` rows (the target actor N rows a sample, not N per robot), which is what lets a swarm's round cost
grow with N rather than N². The per-robot math is :mod:`flock_torchrl.objectives.functional`'s. A transition's
priority is the mean over robots of ``|δ_i|``, one number for the one critic.
"""
from __future__ import annotations

from typing import NamedTuple

import torch
from tensordict import TensorDictBase

from flock_torchrl.objectives.functional import actor_loss, critic_loss, td_target
from flock_torchrl.objectives.maddpg import MADDPGLoss
from flock_torchrl.objectives.optimizers import MADDPGOptimizers

__all__ = ["JointResult", "JointSharedUpdate"]


class JointResult(NamedTuple):
    """What one joint step returns (all detached).

    Attributes:
        value_loss: each robot's critic loss ``[N]`` (before the step). actor_loss: each robot's actor loss ``[N]``.
        abs_td_error: ``|δ|`` ``[B, N]`` before the critic step. priority: its mean over robots ``[B]``.
        critic_grad_norm, actor_grad_norm: the shared gradients' norms before clipping (scalars).
    """

    value_loss: torch.Tensor
    actor_loss: torch.Tensor
    abs_td_error: torch.Tensor
    priority: torch.Tensor
    critic_grad_norm: torch.Tensor
    actor_grad_norm: torch.Tensor


class JointSharedUpdate:
    """The joint step of a :class:`~flock_torchrl.objectives.MADDPGLoss` over the project's shared set networks.

    Args:
        loss: a loss whose actor is a :class:`~flock_torchrl.modules.DeepSetsActor` and whose critic a
            :class:`~flock_torchrl.modules.PooledCritic` or :class:`~flock_torchrl.modules.LocalCritic`
            (``model=deepsets`` / ``model=local``): one set of weights for every robot.
        optimizers: the loss's optimizers (every robot holds the same shared optimizer).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import make_local_critic, make_set_actor
        >>> actor = make_set_actor(Bounded(-1.0, 1.0, shape=(4, 2)), rho_c=0.2, neighbour_slots=2)
        >>> loss = MADDPGLoss(actor, make_local_critic(2, rho_c=0.2, neighbours=2, neighbour_slots=2), n_agents=4)
        >>> update = JointSharedUpdate(loss, MADDPGOptimizers(loss))
        >>> obs = 6 + 5 * 2
        >>> batch = TensorDict({("agents", "observation"): torch.randn(8, 4, obs),
        ...     ("agents", "action"): torch.zeros(8, 4, 2), ("next", "agents", "observation"): torch.randn(8, 4, obs),
        ...     ("next", "agents", "reward"): torch.randn(8, 4, 1),
        ...     ("next", "terminated"): torch.zeros(8, 1, dtype=torch.bool)}, [8])
        >>> update.step(batch).priority.shape
        torch.Size([8])
    """

    def __init__(self, loss: MADDPGLoss, optimizers: MADDPGOptimizers) -> None:
        if not loss.uses_set_networks:
            raise TypeError("update_mode=joint steps one shared actor and critic: it needs the set networks "
                            "(model=deepsets or model=local)")
        self.loss, self.optimizers = loss, optimizers
        self.actor, self.critic = loss.actor_network.module, loss.value_network.module

    def step(self, batch: TensorDictBase) -> JointResult:
        """One critic step, then one actor step, on every robot's rows of ``batch``."""
        value, target = self._values_and_targets(batch)
        weight = self.loss._priority_weight(batch, value.shape[:-2], value.dtype)
        per_robot, abs_td_error = critic_loss(value, target, None if weight is None else weight.unsqueeze(-1), dim=0)
        critic_grad = self.optimizers.step_critic(0, per_robot.mean())
        actor_per_robot = self._actor_losses(batch)
        actor_grad = self.optimizers.step_actor(0, actor_per_robot.mean())
        return JointResult(per_robot.detach(), actor_per_robot.detach(), abs_td_error, abs_td_error.mean(-1),
                           critic_grad.detach(), actor_grad.detach())

    def _values_and_targets(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``Q_i(x, a)`` with gradient and the TD targets ``y_i``, each ``[B, N, 1]``."""
        keys, loss = self.loss.loss_keys, self.loss
        reward = batch.get(keys.next_reward)
        terminated = batch.get(keys.next_terminated).bool()
        if terminated.ndim == reward.ndim - 1:  # one flag per env [B, 1]: the same for every robot
            terminated = terminated.unsqueeze(-2)
        next_observation = batch.get(keys.next_observation)
        with torch.no_grad():
            with loss.target_actor_network_params.to_module(loss.actor_network):
                next_action = self.actor(next_observation)[0]
            with loss.target_value_network_params.to_module(loss.value_network):
                next_value = self.critic(next_observation, next_action)
            target = td_target(reward, next_value, terminated, loss.gamma)
        return self.critic(batch.get(keys.observation), batch.get(keys.action)), target

    def _actor_losses(self, batch: TensorDictBase) -> torch.Tensor:
        """Eq. (7) per robot ``[N]``: each robot's own action from the policy, the others' from the batch."""
        keys, loss = self.loss.loss_keys, self.loss
        observation = batch.get(keys.observation)
        policy_action, param = self.actor(observation)
        with loss.value_network_params.detach().to_module(loss.value_network):
            value = self.critic(observation, batch.get(keys.action).detach(), own_action=policy_action)
        return actor_loss(value, param, loss.actor_regularization, dim=(0, -1))
