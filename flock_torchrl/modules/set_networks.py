"""Permutation-invariant MADDPG networks whose size does not depend on the number of robots.

The env's flat observation (:func:`flock_torchrl.envs.perception.build_observation`) holds, per robot, its own
features, a block per other robot and a block per obstacle. :func:`split_observation` reads it back as sets;
:class:`DeepSetsActor` encodes every element of a set with one shared MLP, pools the set (a masked mean and / or
max) and maps ``[own, pooled]`` to an action; :class:`PooledCritic` does the same for ``Q_i(s, a)`` over all
other robots, with their own features and actions (a mean-field critic). Neither holds a per-robot weight, so
the same weights serve every robot and fly any number of robots and obstacles.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.modules import MLP, Actor

from flock_torchrl.modules.actors import bounds_from_spec
from flock_torchrl.modules.sizes import NetworkSize, SetEncoderSize

__all__ = [
    "OWN_FEATURES",
    "NEIGHBOUR_FEATURES",
    "OBSTACLE_FEATURES",
    "POOLINGS",
    "ObservationSets",
    "obstacle_count",
    "split_observation",
    "other_robot_index",
    "masked_pool",
    "SetEncoder",
    "DeepSetsActor",
    "PooledCritic",
    "make_set_actor",
    "make_set_critic",
]

OWN_FEATURES = 6  # own position (2), own velocity (2), target minus own position (2)
NEIGHBOUR_FEATURES = 4  # relative position (2), relative velocity (2) of one other robot
OBSTACLE_FEATURES = 5  # relative position (2), relative velocity (2), seen flag (1) of one obstacle
SLOT_FEATURES = 5  # the local layout's robot slot: relative position (2), relative velocity (2), present flag (1)
POOLINGS = ("mean", "max", "mean_max")


@dataclass(frozen=True)
class ObservationSets:
    """One flat observation ``[*B, N, F]`` read as sets.

    Attributes:
        own: ``[*B, N, 6]``, each robot's own features.
        neighbours: ``[*B, N, N-1, 4]``, robot i's view of robot j (j != i, increasing); in the local layout
            ``[*B, N, K, 4]``, its K nearest others.
        neighbour_mask: ``[*B, N, N-1]`` (``[*B, N, K]``), whether j is present and within the communication range
            of i.
        obstacles: ``[*B, N, M, 5]``, robot i's obstacle blocks (zeros where unseen).
        obstacle_mask: ``[*B, N, M]``, whether robot i perceives the obstacle.
    """

    own: torch.Tensor
    neighbours: torch.Tensor
    neighbour_mask: torch.Tensor
    obstacles: torch.Tensor
    obstacle_mask: torch.Tensor


def obstacle_count(n_robots: int, observation_dim: int, neighbour_slots: int | None = None) -> int:
    """The number of obstacle blocks ``M`` in an observation of size ``6 + 4 (N-1) + 5 M`` (``6 + 5 K + 5 M`` in
    the local layout of ``neighbour_slots`` K).

    Raises:
        ValueError: if ``observation_dim`` is not of that form.

    Examples:
        >>> obstacle_count(3, 6 + 4 * 2 + 5 * 4), obstacle_count(50, 6 + 5 * 6 + 5 * 4, neighbour_slots=6)
        (4, 4)
    """
    robots = NEIGHBOUR_FEATURES * (n_robots - 1) if neighbour_slots is None else SLOT_FEATURES * neighbour_slots
    rest = observation_dim - OWN_FEATURES - robots
    if n_robots < 1 or rest < 0 or rest % OBSTACLE_FEATURES:
        layout = (f"{NEIGHBOUR_FEATURES}(N-1)" if neighbour_slots is None
                  else f"{SLOT_FEATURES} x {neighbour_slots} neighbour slots")
        raise ValueError(f"an observation of size {observation_dim} for {n_robots} robots is not "
                         f"{OWN_FEATURES} + {layout} + {OBSTACLE_FEATURES}M features")
    return rest // OBSTACLE_FEATURES


def split_observation(observation: torch.Tensor, rho_c: float, n_robots: int | None = None,
                      neighbour_slots: int | None = None) -> ObservationSets:
    """Reads ``[*B, R, F]`` flat observations as own features, a neighbour set and an obstacle set.

    The other robots' block is ``2(N-1)`` relative positions (x, y per robot) followed by ``2(N-1)``
    relative velocities, or with ``neighbour_slots`` K (the env's ``observed_neighbours``) K slots of (relative
    position, relative velocity, present flag); each obstacle block is (position, velocity, seen flag).

    Args:
        observation: ``[*B, R, F]`` with ``F = 6 + 4(N-1) + 5M``: the rows of ``R`` robots of a flock of ``N``.
        rho_c: communication range; a neighbour is in range when its distance is at most ``rho_c``.
        n_robots: the flock size ``N``; by default ``R`` (every robot's row is given). Pass it to read the rows
            of some robots only, e.g. ``observation[..., i:i + 1, :]``. The local layout does not depend on it.
        neighbour_slots: K of the local layout; ``None`` for the layout of every other robot.

    Examples:
        >>> sets = split_observation(torch.zeros(7, 3, 6 + 4 * 2 + 5 * 4), rho_c=0.2)
        >>> tuple(sets.neighbours.shape), tuple(sets.obstacles.shape), bool(sets.obstacle_mask.any())
        ((7, 3, 2, 4), (7, 3, 4, 5), False)
    """
    n = observation.shape[-2] if n_robots is None else n_robots
    if neighbour_slots is not None:
        return _split_local(observation, rho_c, neighbour_slots)
    m = obstacle_count(n, observation.shape[-1])
    batch = observation.shape[:-1]
    others = n - 1
    own, rel_pos, rel_vel, obstacle_block = observation.split(
        [OWN_FEATURES, 2 * others, 2 * others, OBSTACLE_FEATURES * m], dim=-1
    )
    rel_pos = rel_pos.reshape(*batch, others, 2)
    neighbours = torch.cat([rel_pos, rel_vel.reshape(*batch, others, 2)], dim=-1)
    obstacles = obstacle_block.reshape(*batch, m, OBSTACLE_FEATURES)
    return ObservationSets(
        own=own,
        neighbours=neighbours,
        neighbour_mask=torch.linalg.vector_norm(rel_pos, dim=-1) <= rho_c,
        obstacles=obstacles,
        obstacle_mask=obstacles[..., -1] > 0,
    )


def _split_local(observation: torch.Tensor, rho_c: float, slots: int) -> ObservationSets:
    """:func:`split_observation` of the local layout ``6 + 5 K + 5 M``."""
    m = obstacle_count(1, observation.shape[-1], neighbour_slots=slots)
    batch = observation.shape[:-1]
    own, robot_block, obstacle_block = observation.split(
        [OWN_FEATURES, SLOT_FEATURES * slots, OBSTACLE_FEATURES * m], dim=-1)
    robots = robot_block.reshape(*batch, slots, SLOT_FEATURES)
    neighbours = robots[..., :NEIGHBOUR_FEATURES]
    in_range = torch.linalg.vector_norm(neighbours[..., :2], dim=-1) <= rho_c
    obstacles = obstacle_block.reshape(*batch, m, OBSTACLE_FEATURES)
    return ObservationSets(own=own, neighbours=neighbours, neighbour_mask=in_range & (robots[..., -1] > 0),
                           obstacles=obstacles, obstacle_mask=obstacles[..., -1] > 0)


def other_robot_index(n: int, device: torch.device | str | None = None) -> torch.Tensor:
    """``[N, N-1]``: the robot j in slot k of robot i's neighbour set (``j = k`` below i, ``k + 1`` above).

    Examples:
        >>> other_robot_index(3).tolist()
        [[1, 2], [0, 2], [0, 1]]
    """
    slot = torch.arange(n - 1, device=device).unsqueeze(0)
    return slot + (slot >= torch.arange(n, device=device).unsqueeze(1)).long()


def masked_pool(elements: torch.Tensor, mask: torch.Tensor | None, pooling: str) -> torch.Tensor:
    """Pools ``[*, K, H]`` over the elements where ``mask`` ``[*, K]`` holds; an empty set pools to zeros.

    ``mean`` averages the kept elements, ``max`` takes their feature-wise maximum, ``mean_max`` concatenates
    both (``[*, 2H]``). Masked-out elements contribute exactly nothing, whatever their finite values.
    ``mask=None`` keeps every element.

    Examples:
        >>> x = torch.tensor([[[1.0], [3.0], [100.0]]])
        >>> masked_pool(x, torch.tensor([[True, True, False]]), "mean_max").tolist()
        [[2.0, 3.0]]
    """
    if pooling not in POOLINGS:
        raise ValueError(f"pooling must be one of {list(POOLINGS)}, got {pooling!r}")
    if elements.shape[-2] == 0:
        width = elements.shape[-1] * (2 if pooling == "mean_max" else 1)
        return elements.new_zeros(*elements.shape[:-2], width)
    if mask is None:
        return _pool_all(elements, pooling)
    # A multiply and an add broadcast the [*, K, 1] mask far faster than torch.where over [*, K, H] on CPU; both
    # give the same values: x * 1 = x and x + 0 = x exactly, x * 0 = 0, x - inf = -inf for finite x.
    kept = mask.unsqueeze(-1).to(elements.dtype)
    count = kept.sum(-2)
    pooled = []
    if pooling in ("mean", "mean_max"):
        pooled.append((elements * kept).sum(-2) / count.clamp(min=1))
    if pooling in ("max", "mean_max"):
        floor = torch.zeros_like(kept).masked_fill_(kept == 0, float("-inf"))
        largest = (elements + floor).amax(-2)
        pooled.append(torch.where(count > 0, largest, torch.zeros((), dtype=largest.dtype, device=largest.device)))
    return torch.cat(pooled, dim=-1)


def _pool_all(elements: torch.Tensor, pooling: str) -> torch.Tensor:
    """The unmasked pool of a non-empty ``[*, K, H]`` set."""
    if pooling == "mean":
        return elements.mean(-2)
    if pooling == "max":
        return elements.amax(-2)
    return torch.cat([elements.mean(-2), elements.amax(-2)], dim=-1)


def _element_mlp(in_features: int, depth: int, num_cells: int, activation_class: type[nn.Module],
                 device: torch.device | str | None) -> MLP:
    """A per-element encoder ``in_features -> num_cells``, activated at its output so pooling sees features."""
    return MLP(in_features=in_features, out_features=num_cells, depth=depth, num_cells=num_cells,
               activation_class=activation_class, activate_last_layer=True, device=device)


class SetEncoder(nn.Module):
    """One shared MLP per element, then a masked pool: ``[*, K, in] -> [*, pooled_dim]``.

    Args:
        in_features: features of one element.
        depth: hidden layers of the element MLP. num_cells: its width (and the encoding size).
        pooling: one of :data:`POOLINGS`.
        activation_class: hidden activation. device: parameter device.

    Examples:
        >>> encoder = SetEncoder(4, depth=1, num_cells=8, pooling="mean_max")
        >>> encoder(torch.randn(5, 3, 4), torch.ones(5, 3, dtype=torch.bool)).shape
        torch.Size([5, 16])
    """

    def __init__(self, in_features: int, *, depth: int, num_cells: int, pooling: str,
                 activation_class: type[nn.Module] = nn.ReLU, device: torch.device | str | None = None) -> None:
        super().__init__()
        if pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {list(POOLINGS)}, got {pooling!r}")
        self.pooling = pooling
        self.element = _element_mlp(in_features, depth, num_cells, activation_class, device)
        self.pooled_dim = num_cells * (2 if pooling == "mean_max" else 1)

    def forward(self, elements: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """Encodes and pools ``[*, K, in]``; ``mask`` ``[*, K]`` (``None``: every element) picks what is pooled."""
        return masked_pool(self.element(elements), mask, self.pooling)


class DeepSetsActor(nn.Module):
    """A policy ``mu(o_i)`` shared by all robots: ``head([own, pool(neighbours in range), pool(seen obstacles)])``.

    ``action = loc + scale * tanh(param)`` with ``param`` the head's output (the pre-squash output that MADDPG's
    regularizer squares), as in :class:`~flock_torchrl.modules.TanhBoundedActor`. Returns ``(action, param)``.

    Args:
        low, high: action bounds ``[action_dim]``, the same for every robot.

    Keyword Args:
        rho_c: communication range: the neighbours the policy reads.
        neighbour_slots: K of the env's local layout (``observed_neighbours``); ``None``: every other robot.
        encoder_depth, encoder_cells: the element MLPs. pooling: one of :data:`POOLINGS`.
        head_depth, head_cells: the head MLP. activation_class: hidden activation. device: parameter device.

    Examples:
        >>> actor = DeepSetsActor(-torch.ones(2), torch.ones(2), rho_c=0.2)
        >>> for n in (3, 10):
        ...     action, param = actor(torch.randn(4, n, 6 + 4 * (n - 1) + 5 * 2))
        ...     print(tuple(action.shape))
        (4, 3, 2)
        (4, 10, 2)
    """

    def __init__(self, low: torch.Tensor, high: torch.Tensor, *, rho_c: float, neighbour_slots: int | None = None,
                 encoder_depth: int = SetEncoderSize.depth, encoder_cells: int = SetEncoderSize.num_cells, pooling: str = SetEncoderSize.pooling,
                 head_depth: int = NetworkSize.depth, head_cells: int = NetworkSize.num_cells,
                 activation_class: type[nn.Module] = nn.ReLU, device: torch.device | str | None = None) -> None:
        super().__init__()
        low = torch.as_tensor(low, dtype=torch.get_default_dtype(), device=device)
        high = torch.as_tensor(high, dtype=torch.get_default_dtype(), device=device)
        if low.ndim != 1 or low.shape != high.shape or not torch.all(high > low):
            raise ValueError(f"low and high must be [action_dim] with high > low, got {low} and {high}")
        self.rho_c = float(rho_c)
        self.neighbour_slots = neighbour_slots
        widths = {"depth": encoder_depth, "num_cells": encoder_cells, "pooling": pooling,
                  "activation_class": activation_class, "device": device}
        self.neighbours = SetEncoder(NEIGHBOUR_FEATURES, **widths)
        self.obstacles = SetEncoder(OBSTACLE_FEATURES, **widths)
        in_features = OWN_FEATURES + self.neighbours.pooled_dim + self.obstacles.pooled_dim
        self.head = MLP(in_features=in_features, out_features=low.numel(), depth=head_depth, num_cells=head_cells,
                        activation_class=activation_class, device=device)
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[*B, N, F]`` observations to actions and pre-squash outputs, each ``[*B, N, action_dim]``."""
        return self._act(observation, observation.shape[-2])

    def agent_forward(self, observation: torch.Tensor, agent: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Robot ``agent``'s action and pre-squash output, each ``[*B, action_dim]``, from ``[*B, N, F]``.

        The same values as ``forward(observation)`` at ``[..., agent, :]``, at the cost of one robot instead of ``N``.
        """
        action, param = self._act(observation[..., agent : agent + 1, :], observation.shape[-2])
        return action.squeeze(-2), param.squeeze(-2)

    def rows_forward(self, rows: torch.Tensor, n_robots: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions and pre-squash outputs ``[*B, K, action_dim]`` of ``K`` robots' own observation rows
        ``[*B, K, F]`` in a flock of ``n_robots`` (which fixes the layout of ``F``): what one robot computes on board.
        """
        return self._act(rows, n_robots)

    def _act(self, rows: torch.Tensor, n_robots: int) -> tuple[torch.Tensor, torch.Tensor]:
        sets = split_observation(rows, self.rho_c, n_robots, self.neighbour_slots)
        features = torch.cat([sets.own, self.neighbours(sets.neighbours, sets.neighbour_mask),
                              self.obstacles(sets.obstacles, sets.obstacle_mask)], dim=-1)
        param = self.head(features)
        loc, scale = (self.high + self.low) / 2, (self.high - self.low) / 2
        action = torch.clamp(loc + scale * torch.tanh(param), self.low, self.high)  # loc + scale may round past high
        return action, param


def own_rows(observation: torch.Tensor, own_and_action: torch.Tensor, rows: slice,
             own_action: torch.Tensor | None) -> torch.Tensor:
    """A critic's ``[own features, own action]`` of robots ``rows``: from ``own_and_action`` (the batch's joint
    action), or with ``own_action`` ``[*B, N, A]`` as each robot's own action (the actor loss of every robot)."""
    if own_action is None:
        return own_and_action[..., rows, :]
    return torch.cat([observation[..., rows, :OWN_FEATURES], own_action[..., rows, :]], dim=-1)


class PooledCritic(nn.Module):
    """Centralized ``Q_i(s, a)`` of every robot with one set of weights (a mean-field critic), ``[*B, N, 1]``.

    Robot i's value reads its own features and action, a pool over **all** other robots j of an encoding of
    (i's view of j, whether j is in range, j's own features, j's action), and a pool over the obstacles i
    perceives. The pool over robots is unmasked: the critic is centralized and sees the whole flock.

    Args:
        action_dim: size of one robot's action.

    Keyword Args:
        rho_c: communication range (the in-range flag of each other robot).
        encoder_depth, encoder_cells, pooling, head_depth, head_cells, activation_class, device: as
            :class:`DeepSetsActor`.

    Examples:
        >>> critic = PooledCritic(2, rho_c=0.2)
        >>> critic(torch.randn(4, 5, 6 + 4 * 4 + 5 * 3), torch.randn(4, 5, 2)).shape
        torch.Size([4, 5, 1])
    """

    def __init__(self, action_dim: int, *, rho_c: float,
                 encoder_depth: int = SetEncoderSize.depth, encoder_cells: int = SetEncoderSize.num_cells, pooling: str = SetEncoderSize.pooling,
                 head_depth: int = NetworkSize.depth, head_cells: int = NetworkSize.num_cells,
                 activation_class: type[nn.Module] = nn.ReLU, device: torch.device | str | None = None) -> None:
        super().__init__()
        self.rho_c = float(rho_c)
        self.action_dim = action_dim
        widths = {"depth": encoder_depth, "num_cells": encoder_cells, "pooling": pooling,
                  "activation_class": activation_class, "device": device}
        self.others = SetEncoder(NEIGHBOUR_FEATURES + 1 + OWN_FEATURES + action_dim, **widths)
        self.obstacles = SetEncoder(OBSTACLE_FEATURES, **widths)
        in_features = OWN_FEATURES + action_dim + self.others.pooled_dim + self.obstacles.pooled_dim
        self.head = MLP(in_features=in_features, out_features=1, depth=head_depth, num_cells=head_cells,
                        activation_class=activation_class, device=device)

    def forward(self, observation: torch.Tensor, action: torch.Tensor,
                own_action: torch.Tensor | None = None) -> torch.Tensor:
        """``[*B, N, F]`` observations and ``[*B, N, action_dim]`` actions to values ``[*B, N, 1]``.

        ``own_action`` ``[*B, N, action_dim]``, if given, is the action robot i's own value reads for itself, while
        the others' actions still come from ``action``: ``Q_i(s, a_1, .., own_i, .., a_N)`` for every i at once (the
        actor loss of every robot in one pass).
        """
        return self._values(observation, action, slice(None), own_action)

    def agent_forward(self, observation: torch.Tensor, action: torch.Tensor, agent: int) -> torch.Tensor:
        """Robot ``agent``'s value ``Q_agent(s, a)``, ``[*B, 1]``: ``forward(...)[..., agent, :]`` at one robot's cost."""
        return self._values(observation, action, slice(agent, agent + 1)).squeeze(-2)

    def _values(self, observation: torch.Tensor, action: torch.Tensor, rows: slice,
                own_action: torch.Tensor | None = None) -> torch.Tensor:
        n = observation.shape[-2]
        sets = split_observation(observation[..., rows, :], self.rho_c, n)
        index = other_robot_index(n, observation.device)[rows]
        own_and_action = torch.cat([observation[..., :OWN_FEATURES], action], dim=-1)
        others = torch.cat([sets.neighbours, sets.neighbour_mask.unsqueeze(-1).to(observation.dtype),
                            own_and_action[..., index, :]], dim=-1)  # [*B, R, N-1, 4 + 1 + 6 + A]
        mine = own_rows(observation, own_and_action, rows, own_action)
        features = torch.cat([mine, self.others(others, None),
                              self.obstacles(sets.obstacles, sets.obstacle_mask)], dim=-1)
        return self.head(features)


def make_set_actor(action_spec: TensorSpec, *, rho_c: float, param_key: NestedKey = ("agents", "param"),
                   observation_key: NestedKey = ("agents", "observation"),
                   action_key: NestedKey = ("agents", "action"), **widths) -> Actor:
    """A :class:`DeepSetsActor` as a TorchRL ``Actor`` writing ``action_key`` and ``param_key``.

    Args:
        action_spec: bounded ``[..., n_agents, action_dim]`` spec; every robot must have the same bounds.

    Keyword Args:
        rho_c: communication range. param_key: where the pre-squash output goes (MADDPG's regularizer).
        observation_key, action_key: input and output keys. **widths: :class:`DeepSetsActor`'s keywords.

    Examples:
        >>> from tensordict import TensorDict
        >>> policy = make_set_actor(Bounded(-1.0, 1.0, shape=(3, 2)), rho_c=0.2)
        >>> td = policy(TensorDict({("agents", "observation"): torch.randn(4, 3, 14)}, [4]))
        >>> td["agents", "action"].shape, td["agents", "param"].shape
        (torch.Size([4, 3, 2]), torch.Size([4, 3, 2]))
    """
    leaf_spec = action_spec[action_key] if isinstance(action_spec, Composite) else action_spec
    low, high = bounds_from_spec(leaf_spec)
    if not (torch.all(low == low[0]) and torch.all(high == high[0])):
        raise ValueError("a shared set policy needs the same action bounds for every robot")
    module = DeepSetsActor(low[0], high[0], rho_c=rho_c, **widths)
    agent_spec = Bounded(low=low, high=high, shape=low.shape, dtype=leaf_spec.dtype, device=module.low.device)
    return Actor(module, in_keys=[observation_key], out_keys=[action_key, param_key],
                 spec=Composite({action_key: agent_spec}))


def make_set_critic(action_dim: int, *, rho_c: float, observation_key: NestedKey = ("agents", "observation"),
                    action_key: NestedKey = ("agents", "action"),
                    value_key: NestedKey = ("agents", "state_action_value"), **widths) -> TensorDictModule:
    """A :class:`PooledCritic` as a ``TensorDictModule`` reading observation and action, writing ``value_key``.

    Examples:
        >>> from tensordict import TensorDict
        >>> critic = make_set_critic(2, rho_c=0.2)
        >>> td = TensorDict({("agents", "observation"): torch.randn(4, 3, 14),
        ...                  ("agents", "action"): torch.randn(4, 3, 2)}, [4])
        >>> critic(td)["agents", "state_action_value"].shape
        torch.Size([4, 3, 1])
    """
    return TensorDictModule(PooledCritic(action_dim, rho_c=rho_c, **widths), in_keys=[observation_key, action_key],
                            out_keys=[value_key])
