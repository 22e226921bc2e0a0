"""Per-agent optimizers for MADDPG's sequential updates (Algorithm 1), with grad-norm clipping."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from flock_torchrl.objectives.maddpg import MADDPGLoss

__all__ = ["MADDPGOptimizers"]


class MADDPGOptimizers:
    """One optimizer per actor and one per critic, stepped agent by agent.

    Agent ``i``'s optimizers hold only agent ``i``'s parameters (:meth:`MADDPGLoss.actor_params` /
    :meth:`MADDPGLoss.critic_params`), so stepping them leaves every other agent untouched, Adam moments
    included. With parameter sharing, all agents use the same optimizer object (stepped once per agent
    per round, as Algorithm 1 steps the shared network once per agent).

    Args:
        loss: the MADDPG loss whose networks are optimized.

    Keyword Args:
        actor_lr: actor learning rate (0.01 in the paper).
        critic_lr: critic learning rate (0.01 in the paper).
        max_grad_norm: clip each agent's gradient to this L2 norm before its step (0.5 in openai/maddpg);
            ``None`` disables clipping.
        optimizer_class: the optimizer (``torch.optim.Adam``).
        **optimizer_kwargs: further optimizer arguments (e.g. ``fused=True``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
        >>> from flock_torchrl.objectives import MADDPGLoss, MADDPGOptimizers
        >>> loss = MADDPGLoss(make_maddpg_actor(Bounded(-1.0, 1.0, shape=(2, 2)), 4), make_maddpg_critic(2, 4, 2))
        >>> optimizers = MADDPGOptimizers(loss, actor_lr=0.01, critic_lr=0.01, max_grad_norm=0.5)
        >>> batch = TensorDict({
        ...     ("agents", "observation"): torch.randn(8, 2, 4), ("agents", "action"): torch.zeros(8, 2, 2),
        ...     ("next", "agents", "observation"): torch.randn(8, 2, 4),
        ...     ("next", "agents", "reward"): torch.randn(8, 2, 1),
        ...     ("next", "terminated"): torch.zeros(8, 1, dtype=torch.bool)}, [8])
        >>> grad_norm = optimizers.step_critic(0, loss.value_loss(batch, agent=0)[0])
        >>> grad_norm = optimizers.step_actor(0, loss.actor_loss(batch, agent=0))
    """

    def __init__(
        self,
        loss: MADDPGLoss,
        *,
        actor_lr: float = 0.01,
        critic_lr: float = 0.01,
        max_grad_norm: float | None = 0.5,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        **optimizer_kwargs: Any,
    ) -> None:
        if not isinstance(loss, MADDPGLoss):
            raise TypeError(f"loss must be a MADDPGLoss, got {type(loss).__name__}")
        for name, value in (("actor_lr", actor_lr), ("critic_lr", critic_lr)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if max_grad_norm is not None and not max_grad_norm > 0:
            raise ValueError(f"max_grad_norm must be positive or None, got {max_grad_norm!r}")
        self.max_grad_norm = max_grad_norm
        self.n_agents = loss.n_agents
        self.actor_params = [loss.actor_params(i) for i in range(self.n_agents)]
        self.critic_params = [loss.critic_params(i) for i in range(self.n_agents)]
        self.actor = _per_agent(self.actor_params, optimizer_class, actor_lr, optimizer_kwargs)
        self.critic = _per_agent(self.critic_params, optimizer_class, critic_lr, optimizer_kwargs)
        self.base_lr = {"actor": actor_lr, "critic": critic_lr}

    def set_lr_scale(self, scale: float) -> None:
        """Sets every learning rate to ``scale`` times its initial value (for a schedule driven by the caller).

        The rate is a function of the caller's progress only, so a resumed run needs no scheduler state.
        """
        if not 0.0 < scale <= 1.0:
            raise ValueError(f"lr scale must be in (0, 1], got {scale!r}")
        for name in ("actor", "critic"):
            for optimizer in _distinct(getattr(self, name)):
                for group in optimizer.param_groups:
                    group["lr"] = self.base_lr[name] * scale

    def step_critic(self, agent: int, loss: torch.Tensor) -> torch.Tensor:
        """Backpropagates critic ``agent``'s loss, clips its gradient and steps its optimizer.

        Returns:
            The gradient norm before clipping (a zero tensor when clipping is off).
        """
        return self._step(self.critic[agent], self.critic_params[agent], loss)

    def step_actor(self, agent: int, loss: torch.Tensor) -> torch.Tensor:
        """Backpropagates actor ``agent``'s loss, clips its gradient and steps its optimizer."""
        return self._step(self.actor[agent], self.actor_params[agent], loss)

    def _step(self, optimizer: torch.optim.Optimizer, params: list[nn.Parameter], loss: torch.Tensor) -> torch.Tensor:
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.max_grad_norm is None:
            grad_norm = torch.zeros((), device=loss.device)
        else:
            grad_norm = nn.utils.clip_grad_norm_(params, self.max_grad_norm)
        optimizer.step()
        return grad_norm

    def zero_grad(self) -> None:
        """Clears every agent's gradients."""
        for optimizer in (*self.actor, *self.critic):
            optimizer.zero_grad(set_to_none=True)

    def state_dict(self) -> dict[str, list[dict[str, Any]]]:
        """Optimizer states, one per distinct optimizer (one in all if shared)."""
        return {
            "actor": [opt.state_dict() for opt in _distinct(self.actor)],
            "critic": [opt.state_dict() for opt in _distinct(self.critic)],
        }

    def load_state_dict(self, state_dict: dict[str, list[dict[str, Any]]]) -> None:
        """Restores :meth:`state_dict`."""
        for name in ("actor", "critic"):
            optimizers = _distinct(getattr(self, name))
            states = state_dict[name]
            if len(states) != len(optimizers):
                raise ValueError(f"state_dict holds {len(states)} {name} optimizers, expected {len(optimizers)}")
            for optimizer, state in zip(optimizers, states, strict=True):
                optimizer.load_state_dict(state)


def _per_agent(
    params: list[list[nn.Parameter]],
    optimizer_class: type[torch.optim.Optimizer],
    lr: float,
    kwargs: dict[str, Any],
) -> list[torch.optim.Optimizer]:
    """One optimizer per distinct parameter list; agents that share parameters share the optimizer."""
    by_first_param: dict[int, torch.optim.Optimizer] = {}
    optimizers = []
    for agent_params in params:
        key = id(agent_params[0])
        if key not in by_first_param:
            by_first_param[key] = optimizer_class(agent_params, lr=lr, **kwargs)
        optimizers.append(by_first_param[key])
    return optimizers


def _distinct(optimizers: list[torch.optim.Optimizer]) -> list[torch.optim.Optimizer]:
    seen: dict[int, torch.optim.Optimizer] = {}
    for optimizer in optimizers:
        seen.setdefault(id(optimizer), optimizer)
    return list(seen.values())
