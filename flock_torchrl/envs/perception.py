"""What robots know: distances, the communication graph, shared perception (Fig. 2), observations.

Inputs are env-last tensors ``[K, 2, B]`` (see :mod:`flock_torchrl.envs.dynamics`); pairwise offsets are
``[N, K, 2, B]`` and pairwise distances ``[N, K, B]``, robot i first. Only :func:`build_observation`
returns the public ``[B, N, obs_dim]`` layout, and :func:`perceived_obstacles` takes batch-first positions
(for the controller and the plots).
"""
from __future__ import annotations

import math

import torch

from flock_torchrl.envs.dynamics import planar_norm


def pairwise_offsets(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """``out[i, k] = dst[k] - src[i]`` for env-last ``src`` ``[N, 2, B]`` and ``dst`` ``[K, 2, B]``."""
    return dst.unsqueeze(0) - src.unsqueeze(1)


def communication_graph(robot_dist: torch.Tensor, rho_c: float, not_self: torch.Tensor | None = None) -> torch.Tensor:
    """Adjacency ``[N, N, B]`` of the undirected graph with an edge where ``‖p_i - p_j‖ ≤ ρ_c`` (no self loops).

    ``not_self`` (``[N, N, 1]`` bool, off-diagonal) may be passed in to avoid rebuilding it every step.
    """
    if not_self is None:
        n = robot_dist.shape[0]
        not_self = ~torch.eye(n, dtype=torch.bool, device=robot_dist.device).unsqueeze(-1)
    return (robot_dist <= rho_c) & not_self


def shared_perception(adjacency: torch.Tensor, obstacle_dist: torch.Tensor, rho_p: float) -> torch.Tensor:
    """Which obstacles each robot knows of, ``[N, M, B]`` bool.

    Robot i sees obstacle k if i itself, or any of its communication neighbours, is within ρ_p of k
    (paper Fig. 2: one hop of communication shares a sensed obstacle's position).
    """
    direct = obstacle_dist <= rho_p
    relayed = (adjacency.unsqueeze(2) & direct.unsqueeze(0)).any(1)
    return direct | relayed


def other_pair_index(n: int, device: torch.device | str) -> torch.Tensor:
    """Flat indices ``i * N + j`` of the ordered pairs with ``j != i``, grouped by i, j increasing: ``[N (N-1)]``."""
    idx = torch.arange(n * n, device=device).reshape(n, n)
    mask = ~torch.eye(n, dtype=torch.bool, device=device)
    return idx[mask]


def nearest_first(obstacle_dist: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
    """Per robot, the slot ``[N, M, B]`` of each obstacle when ordered perceived-nearest first, unperceived last.

    Slot of obstacle k = the number of obstacles that come before it: nearer ones, and equally near ones of a
    lower index (a stable order; all unperceived obstacles tie at infinity, so they keep their index order).
    Counting by pairwise comparisons costs ``M²`` elementwise ops per robot, much less than a sort of ``M``
    values along a middle dim on the CPU.

    Args:
        obstacle_dist: ``[N, M, B]``.  seen: ``[N, M, B]`` bool (:func:`shared_perception`).

    Examples:
        >>> dist = torch.tensor([[[0.2], [0.05], [0.2], [0.1]]])  # one robot, four obstacles, one env
        >>> seen = torch.tensor([[[True], [True], [True], [False]]])
        >>> nearest_first(dist, seen).squeeze(-1).tolist()  # 1 first, then 0 and 2 (a tie), the unseen 3 last
        [[1, 0, 2, 3]]
    """
    key = torch.where(seen, obstacle_dist, torch.full_like(obstacle_dist, float("inf")))
    m = key.shape[1]
    other, this = key.unsqueeze(2), key.unsqueeze(1)  # [N, M(other), 1, B], [N, 1, M(this), B]
    lower_index = torch.ones(m, m, dtype=torch.bool, device=key.device).triu(1).unsqueeze(-1)  # other < this
    return ((other < this) | ((other == this) & lower_index)).sum(1)


def build_observation(
    robot_pos: torch.Tensor,
    robot_vel: torch.Tensor,
    target_offsets: torch.Tensor,
    robot_offsets: torch.Tensor,
    obstacle_offsets: torch.Tensor,
    obstacle_vel: torch.Tensor,
    seen: torch.Tensor,
    others: torch.Tensor,
    slots: torch.Tensor | None = None,
) -> torch.Tensor:
    """Robot-centric observation ``[B, N, obs_dim]`` from env-last inputs.

    Layout per robot i: own position (2), own velocity (2), target minus own position (2), the other
    robots' relative positions (2(N-1), j in increasing order, x then y) and relative velocities (2(N-1)),
    then for every obstacle k its relative position (2), relative velocity (2) and a seen flag (1).
    Unseen obstacles are all zeros, so an observation never holds what its robot cannot perceive.
    With ``slots`` (``[N, M, B]``, e.g. :func:`nearest_first`) robot i's obstacle k goes to slot ``slots[i, k]``
    (a permutation of ``0..M-1`` per robot and env).

    Args:
        robot_pos, robot_vel, target_offsets: ``[N, 2, B]``.
        robot_offsets: ``[N, N, 2, B]`` (j minus i).  obstacle_offsets: ``[N, M, 2, B]``.
        obstacle_vel: ``[M, 2, B]``.  seen: ``[N, M, B]`` bool.  others: :func:`other_pair_index`.
    """
    n, _, b = robot_pos.shape
    rel_vel = pairwise_offsets(robot_vel, robot_vel)
    other_pos = robot_offsets.reshape(n * n, 2, b).index_select(0, others).reshape(n, -1, b)
    other_vel = rel_vel.reshape(n * n, 2, b).index_select(0, others).reshape(n, -1, b)
    seen_f = seen.to(robot_pos.dtype).unsqueeze(2)  # [N, M, 1, B]
    obstacle_rel_vel = pairwise_offsets(robot_vel, obstacle_vel)
    obstacle_block = torch.cat([obstacle_offsets * seen_f, obstacle_rel_vel * seen_f, seen_f], dim=2)
    if slots is not None:
        index = slots.unsqueeze(2).expand_as(obstacle_block)
        obstacle_block = torch.empty_like(obstacle_block).scatter_(1, index, obstacle_block)
    features = torch.cat(
        [robot_pos, robot_vel, target_offsets, other_pos, other_vel, obstacle_block.reshape(n, -1, b)], dim=1
    )  # [N, F, B]
    # One 2-D transpose to the public layout is the cheapest way back to [B, N, F].
    return features.reshape(-1, b).t().contiguous().reshape(b, n, -1)


def observation_dim(n_robots: int, n_obstacles: int) -> int:
    """Size of :func:`build_observation`'s last dimension."""
    return 6 + 4 * (n_robots - 1) + 5 * n_obstacles


def perceived_obstacles(
    robot_pos: torch.Tensor, obstacle_pos: torch.Tensor, rho_c: float, rho_p: float
) -> torch.Tensor:
    """Shared perception (paper Fig. 2) of batch-first positions: ``[*B, N, M]`` bool, robot i sees obstacle k
    if i, or a robot within ``rho_c`` of i, is within ``rho_p`` of k.

    The env's own rule (:func:`shared_perception` on its env-last layout), for code that holds batch-first
    positions: the controller and the plots then know exactly the obstacles that the observations flag as seen.

    Args:
        robot_pos: ``[*B, N, 2]``.  obstacle_pos: ``[*B, M, 2]`` (same batch shape).
        rho_c: communication range.  rho_p: sensing range.

    Examples:
        >>> import torch
        >>> robots = torch.tensor([[0.0, 0.0], [0.15, 0.0], [1.0, 1.0]])
        >>> obstacle = torch.tensor([[0.4, 0.0]])  # 0.25 from robot 1 only
        >>> perceived_obstacles(robots, obstacle, rho_c=0.2, rho_p=0.3).squeeze(-1).tolist()
        [True, True, False]
    """
    batch = robot_pos.shape[:-2]
    planar = robot_pos.dim() >= 2 and robot_pos.shape[-1] == 2 and obstacle_pos.shape[-1:] == (2,)
    if not planar or obstacle_pos.shape[:-2] != batch:
        raise ValueError(f"robot_pos must be [*B, N, 2] and obstacle_pos [*B, M, 2] with the same batch, got "
                         f"{list(robot_pos.shape)} and {list(obstacle_pos.shape)}")
    n, m = robot_pos.shape[-2], obstacle_pos.shape[-2]
    robots, obstacles = _env_last(robot_pos), _env_last(obstacle_pos)
    adjacency = communication_graph(planar_norm(pairwise_offsets(robots, robots)), rho_c)
    seen = shared_perception(adjacency, planar_norm(pairwise_offsets(robots, obstacles)), rho_p)  # [N, M, B]
    return seen.permute(2, 0, 1).reshape(*batch, n, m)


def _env_last(points: torch.Tensor) -> torch.Tensor:
    """Batch-first ``[*B, K, 2]`` points as the env's env-last ``[K, 2, B]`` (``B`` the flattened batch)."""
    k = points.shape[-2]
    flat = points.reshape(math.prod(points.shape[:-2]), k, 2)
    # contiguous: the env's perception runs about twice as fast on it as on the permuted view
    return (flat if flat.is_floating_point() else flat.float()).permute(1, 2, 0).contiguous()
