"""A centralized critic that reads each robot's neighbourhood: its cost per robot does not grow with the flock.

:class:`~flock_torchrl.modules.set_networks.PooledCritic` encodes, for robot i, every other robot: ``N - 1``
encodings per robot, ``N (N - 1)`` per joint sample. :class:`LocalCritic` encodes only robot i's ``K`` nearest
others (found from the robots' own positions, which every observation holds), the obstacles robot i perceives, and
one summary of the whole flock (the mean of the robots' own features, ``O(N)`` once per sample). Robot i's value
then needs the actions of robot i and its K nearest only: a target value costs ``K + 1`` target-actor rows, not N.
"""
from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP

from flock_torchrl.modules.set_networks import (
    NEIGHBOUR_FEATURES,
    OBSTACLE_FEATURES,
    OWN_FEATURES,
    SetEncoder,
    own_rows,
    split_observation,
)
from flock_torchrl.modules.sizes import NetworkSize, SetEncoderSize

__all__ = ["LocalCritic", "nearest_robot_ids", "make_local_critic"]


def nearest_robot_ids(positions: torch.Tensor, rows: slice, k: int) -> torch.Tensor:
    """``[*B, R, min(k, N-1)]``: the ids of the ``k`` robots nearest each robot of ``rows``, nearest first.

    Args:
        positions: ``[*B, N, 2]`` every robot's position.  rows: the robots whose neighbours are wanted.
        k: how many neighbours.

    Examples:
        >>> x = torch.tensor([[0.0, 0.0], [0.3, 0.0], [0.1, 0.0], [1.0, 0.0]])
        >>> nearest_robot_ids(x, slice(None), 2).tolist()
        [[2, 1], [2, 0], [0, 1], [1, 2]]
    """
    n = positions.shape[-2]
    own = positions[..., rows, :]
    distance = torch.linalg.vector_norm(positions.unsqueeze(-3) - own.unsqueeze(-2), dim=-1)  # [*B, R, N]
    ids = torch.arange(n, device=positions.device)
    is_self = ids[rows].unsqueeze(-1) == ids  # [R, N]
    distance = distance.masked_fill(is_self, float("inf"))
    return distance.topk(min(k, n - 1), dim=-1, largest=False, sorted=True).indices


def _rows_of(values: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
    """``out[*b, r, k] = values[*b, ids[*b, r, k]]`` for ``values`` ``[*B, N, F]``: one flat ``index_select``,
    whose backward adds into ``[*B, N, F]`` (a gather from the ``[*B, R, N, F]`` broadcast would build that)."""
    n, f = values.shape[-2:]
    samples = values[..., 0, 0].numel()
    index = ids.reshape(samples, -1) + n * torch.arange(samples, device=ids.device).unsqueeze(-1)
    return values.reshape(-1, f).index_select(0, index.reshape(-1)).reshape(*ids.shape, f)


class LocalCritic(nn.Module):
    """``Q_i(s, a)`` of every robot from its neighbourhood, one set of weights for all robots, ``[*B, N, 1]``.

    Robot i's value reads: its own features and action; a pool over its ``neighbours`` nearest other robots j
    of an encoding of (i's view of j, whether j is within ``rho_c``, j's own features, j's action); a pool over
    the obstacles i perceives; and the mean own features of the whole flock (where the flock is, how it moves,
    how far it is from the target), which carries the cohesion of robots beyond the K nearest.

    Args:
        action_dim: size of one robot's action.

    Keyword Args:
        rho_c: communication range (the in-range flag of each neighbour).
        neighbours: K, how many nearest robots each value reads.
        neighbour_slots: the observation's layout (the env's ``observed_neighbours``; ``None``: every robot),
            needed to find its obstacle blocks.
        encoder_depth, encoder_cells, pooling, head_depth, head_cells, activation_class, device: as
            :class:`~flock_torchrl.modules.set_networks.DeepSetsActor`.

    Examples:
        >>> critic = LocalCritic(2, rho_c=0.2, neighbours=3, neighbour_slots=3)
        >>> for n in (2, 20):
        ...     print(tuple(critic(torch.randn(4, n, 6 + 5 * 3 + 5 * 2), torch.randn(4, n, 2)).shape))
        (4, 2, 1)
        (4, 20, 1)
    """

    def __init__(self, action_dim: int, *, rho_c: float, neighbours: int, neighbour_slots: int | None,
                 encoder_depth: int = SetEncoderSize.depth, encoder_cells: int = SetEncoderSize.num_cells,
                 pooling: str = SetEncoderSize.pooling, head_depth: int = NetworkSize.depth,
                 head_cells: int = NetworkSize.num_cells, activation_class: type[nn.Module] = nn.ReLU,
                 device: torch.device | str | None = None) -> None:
        super().__init__()
        if isinstance(neighbours, bool) or not isinstance(neighbours, int) or neighbours < 1:
            raise ValueError(f"neighbours must be an int >= 1, got {neighbours!r}")
        self.rho_c, self.neighbours, self.neighbour_slots = float(rho_c), neighbours, neighbour_slots
        self.action_dim = action_dim
        widths = {"depth": encoder_depth, "num_cells": encoder_cells, "pooling": pooling,
                  "activation_class": activation_class, "device": device}
        self.others = SetEncoder(NEIGHBOUR_FEATURES + 1 + OWN_FEATURES + action_dim, **widths)
        self.obstacles = SetEncoder(OBSTACLE_FEATURES, **widths)
        in_features = 2 * OWN_FEATURES + action_dim + self.others.pooled_dim + self.obstacles.pooled_dim
        self.head = MLP(in_features=in_features, out_features=1, depth=head_depth, num_cells=head_cells,
                        activation_class=activation_class, device=device)

    def forward(self, observation: torch.Tensor, action: torch.Tensor,
                own_action: torch.Tensor | None = None) -> torch.Tensor:
        """``[*B, N, F]`` observations and ``[*B, N, action_dim]`` actions to values ``[*B, N, 1]``; ``own_action``
        as in :meth:`~flock_torchrl.modules.set_networks.PooledCritic.forward` (each robot's own action, the
        others' from ``action``)."""
        return self._values(observation, action, slice(None), own_action)

    def agent_forward(self, observation: torch.Tensor, action: torch.Tensor, agent: int) -> torch.Tensor:
        """Robot ``agent``'s value ``[*B, 1]``: ``forward(...)[..., agent, :]`` at one robot's cost."""
        return self._values(observation, action, slice(agent, agent + 1)).squeeze(-2)

    def neighbour_ids(self, observation: torch.Tensor, agent: int) -> torch.Tensor:
        """``[*B, K]``: the robots whose actions robot ``agent``'s value reads besides its own."""
        return nearest_robot_ids(observation[..., :2], slice(agent, agent + 1), self.neighbours).squeeze(-2)

    def _values(self, observation: torch.Tensor, action: torch.Tensor, rows: slice,
                own_action: torch.Tensor | None = None) -> torch.Tensor:
        n = observation.shape[-2]
        own_and_action = torch.cat([observation[..., :OWN_FEATURES], action], dim=-1)  # [*B, N, 6 + A]
        mine = own_rows(observation, own_and_action, rows, own_action)  # [*B, R, 6 + A]
        ids = nearest_robot_ids(observation[..., :2], rows, self.neighbours)  # [*B, R, K]
        batch, r = ids.shape[:-2], ids.shape[-2]
        gathered = _rows_of(own_and_action, ids)  # [*B, R, K, 6 + A]
        view = gathered[..., :NEIGHBOUR_FEATURES] - mine[..., :NEIGHBOUR_FEATURES].unsqueeze(-2)  # rel pos, vel
        in_range = (torch.linalg.vector_norm(view[..., :2], dim=-1, keepdim=True) <= self.rho_c).to(view.dtype)
        sets = split_observation(observation[..., rows, :], self.rho_c, n, self.neighbour_slots)
        flock = observation[..., :OWN_FEATURES].mean(-2, keepdim=True).expand(*batch, r, OWN_FEATURES)
        features = torch.cat([mine, flock, self.others(torch.cat([view, in_range, gathered], dim=-1), None),
                              self.obstacles(sets.obstacles, sets.obstacle_mask)], dim=-1)
        return self.head(features)


def make_local_critic(action_dim: int, *, rho_c: float, neighbours: int, neighbour_slots: int | None,
                      observation_key: NestedKey = ("agents", "observation"),
                      action_key: NestedKey = ("agents", "action"),
                      value_key: NestedKey = ("agents", "state_action_value"), **widths) -> TensorDictModule:
    """A :class:`LocalCritic` as a ``TensorDictModule`` reading observation and action, writing ``value_key``.

    Examples:
        >>> from tensordict import TensorDict
        >>> critic = make_local_critic(2, rho_c=0.2, neighbours=2, neighbour_slots=None)
        >>> td = TensorDict({("agents", "observation"): torch.randn(4, 3, 14),
        ...                  ("agents", "action"): torch.randn(4, 3, 2)}, [4])
        >>> critic(td)["agents", "state_action_value"].shape
        torch.Size([4, 3, 1])
    """
    module = LocalCritic(action_dim, rho_c=rho_c, neighbours=neighbours, neighbour_slots=neighbour_slots, **widths)
    return TensorDictModule(module, in_keys=[observation_key, action_key], out_keys=[value_key])
