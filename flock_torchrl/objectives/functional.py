"""MADDPG's per-agent loss, eq. (5)-(7) and (11), as pure functions of one agent's tensors.

Both update paths compute agent ``i``'s losses with these functions, and autograd differentiates them in both:
:class:`~flock_torchrl.objectives.MADDPGLoss` (``value_loss`` / ``actor_loss``, Algorithm 1 agent by agent) calls
them on agent ``i``'s slice of a batch; :class:`~flock_torchrl.objectives.BatchedMADDPGUpdate` calls them once on
the ``N`` agents' values stacked ``[N, K, ...]``, with ``dim`` naming one agent's sample dims (what
:func:`torch.func.vmap` over agents would do, without its per-call cost of ~0.15 ms on these small tensors).
Shapes below are one agent's; ``[*B]`` are the batch dims.

Examples:
    >>> import torch
    >>> reward, next_value = torch.ones(4, 1), torch.full((4, 1), 2.0)
    >>> terminated = torch.tensor([[False], [True], [False], [False]])
    >>> td_target(reward, next_value, terminated, gamma=0.5).squeeze(-1)
    tensor([2., 1., 2., 2.])
    >>> loss, abs_td_error = critic_loss(torch.zeros(4, 1), torch.ones(4, 1))
    >>> float(loss), abs_td_error.tolist()
    (1.0, [1.0, 1.0, 1.0, 1.0])
    >>> own = torch.tensor([[False], [True], [False]])  # agent 1 of 3
    >>> with_own_action(torch.zeros(2, 3, 2), torch.ones(2, 2), own)[0]
    tensor([[0., 0.],
            [1., 1.],
            [0., 0.]])
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = ["actor_loss", "critic_loss", "td_target", "with_own_action"]

_Dims = int | Sequence[int] | None


def td_target(reward: torch.Tensor, next_value: torch.Tensor, terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """Eq. (6): ``y = r_i + γ Q'_i(x', μ'(o'))``, the next value zeroed where ``terminated``, ``[*B, 1]``.

    Truncation is not a terminal: a truncated transition bootstraps (pass ``terminated``, never ``done``).
    """
    return torch.add(reward, next_value.masked_fill(terminated, 0.0), alpha=gamma)


def critic_loss(
    value: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None, *, dim: _Dims = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. (5) / (11): ``mean_k w_k δ_k²`` with ``δ = Q_i(x, a) - y``, and ``|δ|`` ``[*B]`` (detached).

    Args:
        value: ``Q_i(x, a)`` ``[*B, 1]``.
        target: ``y`` of :func:`td_target` ``[*B, 1]`` (without gradient).
        weight: importance weights ``[*B]`` of a prioritized sampler; ``None``: all 1.
        dim: the dims of ``δ`` ``[*B]`` that the mean runs over; ``None``: all (one agent's batch).
    """
    delta = (value - target).squeeze(-1)
    squared = delta.square()
    loss = _mean(squared if weight is None else weight * squared, dim)
    return loss, delta.detach().abs()


def with_own_action(action: torch.Tensor, own_action: torch.Tensor, own: torch.Tensor) -> torch.Tensor:
    """The joint action ``[*B, N, act]`` with only agent ``i``'s row replaced by ``own_action`` ``[*B, act]``.

    ``own`` is the bool one-hot ``[N, 1]`` of agent ``i`` (a tensor, so that the agent can be a mapped dim).
    """
    return torch.where(own, own_action.unsqueeze(-2), action)


def actor_loss(
    value: torch.Tensor, param: torch.Tensor | None, regularization: float, *, dim: _Dims = None
) -> torch.Tensor:
    """Eq. (7): ``-mean Q_i(x, a_1, .., μ_i(o_i), .., a_N)`` plus ``c · mean(param²)`` (openai/maddpg's regularizer).

    Args:
        value: ``Q_i`` with agent ``i``'s action from its policy ``[*B, 1]``, evaluated with detached critic
            parameters (the gradient reaches actor ``i`` only).
        param: actor ``i``'s pre-squash output ``[*B, act]`` (unused when ``regularization`` is 0).
        regularization: ``c``.
        dim: the dims that the means run over; ``None``: all (one agent's batch).
    """
    loss = -_mean(value, dim)
    if regularization:
        loss = loss + regularization * _mean(param.square(), dim)
    return loss


def _mean(x: torch.Tensor, dim: _Dims) -> torch.Tensor:
    return x.mean() if dim is None else x.mean(dim)
