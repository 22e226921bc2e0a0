"""Per-agent optimizers for MADDPG's sequential updates (Algorithm 1), with grad-norm clipping."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from flock_torchrl.config.maddpg import MADDPGConfig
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
        actor_lr: float = MADDPGConfig.actor_lr,
        critic_lr: float = MADDPGConfig.critic_lr,
        max_grad_norm: float | None = MADDPGConfig.max_grad_norm,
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
        self._joints: dict[str, tuple[torch.optim.Optimizer, list[dict]]] = {}  # see step_stacked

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

    def step_stacked(self, network: str, grads: Sequence[torch.Tensor]) -> torch.Tensor:
        """Steps every agent's ``network`` (``"actor"`` or ``"critic"``) from gradients stacked over agents.

        ``grads[l]`` ``[N, *shape]`` holds in row ``i`` agent ``i``'s gradient of its ``l``-th parameter (in
        :attr:`actor_params` / :attr:`critic_params` order). The same as :meth:`step_actor` / :meth:`step_critic`
        for every agent, with these gradients in place of a backward: each agent's gradient is clipped by its own
        norm (``clip_grad_norm_``'s rule, one norm per row; the rows are scaled in place), then each agent's
        optimizer steps on its own parameters and state.

        The ``N`` steps run as one :meth:`~torch.optim.Optimizer.step` of one more optimizer of the agents' class
        and settings over every agent's parameters, whose ``state`` holds the agents' own per-parameter state
        dicts (the same objects, relinked whenever an agent's optimizer replaced its state, e.g. at
        ``load_state_dict``). torch's optimizers (Adam among them) update each parameter from its own gradient
        and state only, so this is the ``N`` per-agent steps, bit for bit (tested); one call instead of ``N``:
        0.23 vs 0.37 ms per network kind, the per-call overhead of ``step`` (3 agents, CPU, fused Adam; with the
        clipping, this method 1.16-1.2x, ``benchmarks/bench_maddpg_update.py --pieces``: ``per_agent_steps``).
        Agents whose optimizers differ in class or settings are stepped one by one. The agents' step hooks are
        not called.

        Returns:
            The gradient norms before clipping ``[N]`` (zeros when clipping is off).

        Raises:
            ValueError: with parameter sharing (one optimizer, which Algorithm 1 steps once per agent in turn).
        """
        optimizers, agent_params = getattr(self, network), getattr(self, f"{network}_params")
        if len(_distinct(optimizers)) != self.n_agents:
            raise ValueError(f"the {network}s share their parameters: step them agent by agent with step_{network}")
        # torch 2.14's fused Adam on CPU reads a non-contiguous gradient in memory order: wrong steps, silently
        grads = [g.contiguous() for g in grads]
        norms = _clip_rows_(grads, self.max_grad_norm)
        for agent, params in enumerate(agent_params):
            for param, grad in zip(params, grads, strict=True):
                param.grad = grad[agent]
        joint = self._joint_optimizer(network)
        for optimizer in [joint] if joint is not None else optimizers:
            optimizer.step()
        for params in agent_params:
            for param in params:
                param.grad = None
        return norms

    def _joint_optimizer(self, network: str) -> torch.optim.Optimizer | None:
        """The optimizer over every agent's ``network`` parameters holding their states (see :meth:`step_stacked`),
        with the agents' current settings; ``None`` if the agents' optimizers differ in class or settings."""
        optimizers, agent_params = getattr(self, network), getattr(self, f"{network}_params")
        if any(type(opt) is not type(optimizers[0]) or len(opt.param_groups) != 1 for opt in optimizers):
            return None
        groups = [opt.param_groups[0] for opt in optimizers]
        if any(not _same_settings(group, groups[0]) for group in groups[1:]):
            return None
        joint, linked = self._joints.get(network, (None, None))
        if joint is None or type(joint) is not type(optimizers[0]):
            flat = [param for params in agent_params for param in params]
            joint, linked = type(optimizers[0])(flat, **_multi_tensor(optimizers[0].defaults)), None
        own = {"params", *_MULTI_TENSOR}  # the joint's own entries: its parameters, its multi-tensor form
        joint.param_groups[0].update((k, v) for k, v in groups[0].items() if k not in own)  # e.g. set_lr_scale
        states = [opt.state for opt in optimizers]  # held, so that a replaced one is never mistaken for it
        if linked is None or any(state is not old for state, old in zip(states, linked, strict=True)):
            # first call, or an agent's optimizer replaced its state (load_state_dict)
            for optimizer, params in zip(optimizers, agent_params, strict=True):
                for param in params:
                    joint.state[param] = optimizer.state[param]  # created empty if never stepped; the step fills it
        self._joints[network] = (joint, states)
        return joint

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


_MULTI_TENSOR = {"foreach": True}


def _multi_tensor(defaults: dict[str, Any]) -> dict[str, Any]:
    """``defaults`` with torch's multi-tensor (``foreach``) form where the agents use its per-tensor loop.

    On CPU torch's optimizers default to a Python loop over tensors; the ``foreach`` form is the same arithmetic
    (Adam: bit for bit, tested) in one call per operation, which over the joint step's ``N`` times more tensors
    costs 0.48 instead of 0.71 ms a network (3 agents, Adam, CPU). Fused optimizers are left as they are.
    """
    if "foreach" not in defaults or defaults.get("fused") or defaults.get("foreach") is False:
        return dict(defaults)
    return {**defaults, **_MULTI_TENSOR}


def _clip_rows_(grads: list[torch.Tensor], max_norm: float | None) -> torch.Tensor:
    """Scales row ``i`` of every stack by ``torch.nn.utils.clip_grad_norm_``'s factor for row ``i``'s norm.

    Returns:
        The rows' norms before scaling ``[N]`` (zeros when ``max_norm`` is ``None``: nothing is scaled).
    """
    if max_norm is None:
        return torch.zeros(grads[0].shape[0], device=grads[0].device)
    norms = torch.linalg.vector_norm(torch.cat([g.view(g.shape[0], -1) for g in grads], dim=1), dim=1)
    factor = (max_norm / (norms + 1e-6)).clamp(max=1.0)  # clip_grad_norm_'s eps and clamp
    for g in grads:
        g.mul_(factor.view(-1, *([1] * (g.ndim - 1))))
    return norms


def _same_settings(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two parameter groups' settings (all but ``params``) are equal; a tensor setting (lr) by value."""
    if a.keys() != b.keys():
        return False
    for key, value in a.items():
        if key == "params":
            continue
        other = b[key]
        if isinstance(value, torch.Tensor) or isinstance(other, torch.Tensor):
            if not (isinstance(value, torch.Tensor) and isinstance(other, torch.Tensor) and torch.equal(value, other)):
                return False
        elif value != other:
            return False
    return True


def _distinct(optimizers: list[torch.optim.Optimizer]) -> list[torch.optim.Optimizer]:
    seen: dict[int, torch.optim.Optimizer] = {}
    for optimizer in optimizers:
        seen.setdefault(id(optimizer), optimizer)
    return list(seen.values())
