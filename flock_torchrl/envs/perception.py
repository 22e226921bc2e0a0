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


def obstacle_pair_votes(m: int, device: torch.device | str, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor,
                                                                                             torch.Tensor]:
    """Constants of :func:`nearest_first` for ``m`` obstacles: the pairs and how each pair's outcome moves a slot.

    Returns ``(pairs, votes, base)``: ``pairs`` ``[2P]`` holds the lower-index obstacle of each of the
    ``P = m(m-1)/2`` unordered pairs, then the higher-index one; ``votes`` ``[m, P]`` is ``+1`` at
    (higher, pair) and ``-1`` at (lower, pair); ``base`` ``[m, 1]`` is the number of pairs whose lower index is
    the obstacle (``m - 1 - k``).

    Examples:
        >>> pairs, votes, base = obstacle_pair_votes(3, "cpu", torch.float32)
        >>> pairs.tolist(), base.squeeze(-1).tolist()
        ([0, 0, 1, 1, 2, 2], [2.0, 1.0, 0.0])
    """
    lower, higher = torch.triu_indices(m, m, 1, device=device)
    pair = torch.arange(lower.numel(), device=device)
    votes = torch.zeros(m, lower.numel(), device=device, dtype=dtype)
    votes[higher, pair] = 1.0
    votes[lower, pair] = -1.0
    base = torch.arange(m - 1, -1, -1, device=device, dtype=dtype).unsqueeze(-1)
    return torch.cat([lower, higher]), votes, base


def nearest_first(
    obstacle_dist: torch.Tensor,
    seen: torch.Tensor,
    pair_votes: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """Per robot, the slot ``[N, M, B]`` of each obstacle when ordered perceived-nearest first, unperceived last.

    Slot of obstacle k = the number of obstacles that come before it: nearer ones, and equally near ones of a
    lower index (a stable order; all unperceived obstacles tie at infinity, so they keep their index order).
    Each of the ``M(M-1)/2`` pairs is compared once (the lower index comes first iff its key is ``<=``); a
    ``[M, P]`` matrix of ±1 votes turns the outcomes into slots in one matmul, which costs far less on the CPU
    than a sort, or a reduction over ``[N, M, M, B]`` comparisons, along a middle dim.

    Args:
        obstacle_dist: ``[N, M, B]``.  seen: ``[N, M, B]`` bool (:func:`shared_perception`).
        pair_votes: :func:`obstacle_pair_votes` for ``M`` (built here if ``None``; pass it in to build it once).

    Examples:
        >>> dist = torch.tensor([[[0.2], [0.05], [0.2], [0.1]]])  # one robot, four obstacles, one env
        >>> seen = torch.tensor([[[True], [True], [True], [False]]])
        >>> nearest_first(dist, seen).squeeze(-1).tolist()  # 1 first, then 0 and 2 (a tie), the unseen 3 last
        [[1, 0, 2, 3]]
    """
    key = torch.where(seen, obstacle_dist, torch.full_like(obstacle_dist, float("inf")))
    if torch.compiler.is_compiling():
        return _slots_by_comparisons(key)
    pairs, votes, base = pair_votes or obstacle_pair_votes(key.shape[1], key.device, key.dtype)
    count = votes.shape[1]
    keys = key.index_select(1, pairs)
    lower_first = (keys[:, :count] <= keys[:, count:]).to(key.dtype)  # [N, P, B]
    return (torch.matmul(votes, lower_first) + base).to(torch.int64)


def _slots_by_comparisons(key: torch.Tensor) -> torch.Tensor:
    """:func:`nearest_first`'s slots as ``M(M-1)`` elementwise comparisons, which inductor fuses into one loop."""
    m = key.shape[1]
    columns = key.unbind(1)
    slots = []
    for k in range(m):
        before = [columns[j] <= columns[k] if j < k else columns[j] < columns[k] for j in range(m) if j != k]
        slots.append(sum((b.to(torch.int64) for b in before), torch.zeros_like(columns[k], dtype=torch.int64)))
    return torch.stack(slots, dim=1)


def place_in_slots(block: torch.Tensor, slots: torch.Tensor) -> torch.Tensor:
    """``out[i, slots[i, k, b], :, b] = block[i, k, :, b]`` for ``block`` ``[N, M, F, B]`` and a permutation ``slots``.

    Eagerly one scatter; under ``torch.compile`` a chain of selects that inductor fuses into the step's loops
    (its scatter is a separate, slower kernel). Both only move values, so they agree bit for bit.

    Examples:
        >>> block = torch.arange(3.0).reshape(1, 3, 1, 1)  # one robot, three obstacles, one feature, one env
        >>> place_in_slots(block, torch.tensor([[[2], [0], [1]]])).flatten().tolist()
        [1.0, 2.0, 0.0]
    """
    if not torch.compiler.is_compiling():
        index = slots.unsqueeze(2).expand_as(block)
        return torch.empty_like(block).scatter_(1, index, block)
    m = block.shape[1]
    placed = []
    for s in range(m):
        value = block[:, m - 1]  # exactly one obstacle lands in slot s: the last one if no other does
        for k in range(m - 1):
            value = torch.where(slots[:, k].unsqueeze(1) == s, block[:, k], value)
        placed.append(value)
    return torch.stack(placed, dim=1)


def nearest_robots(robot_dist: torch.Tensor, not_self: torch.Tensor, k: int) -> torch.Tensor:
    """Per robot, the ids of its ``min(k, N - 1)`` nearest other robots, nearest first (equally near ones by id):
    ``[N, min(k, N-1), B]``.

    Args:
        robot_dist: ``[N, N, B]`` pairwise distances.  not_self: ``[N, N, 1]`` bool, off-diagonal.  k: how many.

    Examples:
        >>> import torch
        >>> x = torch.tensor([0.0, 0.3, 0.1, 1.0])  # four robots on a line, one env
        >>> dist = (x[None, :] - x[:, None]).abs().unsqueeze(-1)
        >>> nearest_robots(dist, ~torch.eye(4, dtype=torch.bool).unsqueeze(-1), 2).squeeze(-1).tolist()
        [[2, 1], [2, 0], [0, 1], [1, 2]]
    """
    n, k = robot_dist.shape[0], min(k, robot_dist.shape[0] - 1)
    others = robot_dist.masked_fill(~not_self, float("inf"))
    if others.dtype == torch.float32 and n <= 1 << 16:
        # Equally near robots by id, as a stable sort orders them, at topk's cost (a stable sort takes 2-3x as
        # long): a non-negative float32's bits order as an int32 does, so (bits << 16) | j is a unique integer key.
        ids = torch.arange(n, device=others.device).view(1, n, 1)
        key = (others.view(torch.int32).to(torch.int64) << 16) | ids
        return key.topk(k, dim=1, largest=False, sorted=True).indices
    return others.sort(dim=1, stable=True).indices[:, :k]


def neighbour_block(robot_offsets: torch.Tensor, robot_vel: torch.Tensor, neighbours: torch.Tensor,
                    slots: int) -> torch.Tensor:
    """The local layout's other-robot part ``[N, 5 slots, B]``: per slot (relative position, relative velocity,
    present flag) of the robot in ``neighbours`` (``[N, K, B]``, :func:`nearest_robots`), zeros past ``K``."""
    n, k, b = neighbours.shape
    index = neighbours.unsqueeze(2).expand(n, k, 2, b)
    rel_pos = robot_offsets.gather(1, index)
    rel_vel = robot_vel.unsqueeze(0).expand(n, n, 2, b).gather(1, index) - robot_vel.unsqueeze(1)
    block = torch.cat([rel_pos, rel_vel, rel_pos.new_ones(n, k, 1, b)], dim=2)  # [N, K, 5, B]
    if slots > k:  # a flock with fewer than `slots` others: the empty slots are zeros, present flag 0
        block = torch.cat([block, block.new_zeros(n, slots - k, 5, b)], dim=1)
    return block.reshape(n, -1, b)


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
    neighbours: torch.Tensor | None = None,
    neighbour_slots: int | None = None,
) -> torch.Tensor:
    """Robot-centric observation ``[B, N, obs_dim]`` from env-last inputs.

    Layout per robot i: own position (2), own velocity (2), target minus own position (2), the other
    robots' relative positions (2(N-1), j in increasing order, x then y) and relative velocities (2(N-1)),
    then for every obstacle k its relative position (2), relative velocity (2) and a seen flag (1).
    Unseen obstacles are all zeros, so an observation never holds what its robot cannot perceive.
    With ``slots`` (``[N, M, B]``, e.g. :func:`nearest_first`) robot i's obstacle k goes to slot ``slots[i, k]``
    (a permutation of ``0..M-1`` per robot and env). With ``neighbour_slots`` K (the local layout) the other
    robots' part is instead K blocks of (relative position, relative velocity, present flag) of the robots in
    ``neighbours`` (:func:`nearest_robots`), nearest first, zeros in the slots past the flock's ``N - 1``.

    Args:
        robot_pos, robot_vel, target_offsets: ``[N, 2, B]``.
        robot_offsets: ``[N, N, 2, B]`` (j minus i).  obstacle_offsets: ``[N, M, 2, B]``.
        obstacle_vel: ``[M, 2, B]``.  seen: ``[N, M, B]`` bool.  others: :func:`other_pair_index`.
    """
    n, _, b = robot_pos.shape
    if neighbour_slots is None:
        rel_vel = pairwise_offsets(robot_vel, robot_vel)
        other_pos = robot_offsets.reshape(n * n, 2, b).index_select(0, others).reshape(n, -1, b)
        other_robots = [other_pos, rel_vel.reshape(n * n, 2, b).index_select(0, others).reshape(n, -1, b)]
    else:
        other_robots = [neighbour_block(robot_offsets, robot_vel, neighbours, neighbour_slots)]
    seen_f = seen.to(robot_pos.dtype).unsqueeze(2)  # [N, M, 1, B]
    obstacle_rel_vel = pairwise_offsets(robot_vel, obstacle_vel)
    obstacle_block = torch.cat([obstacle_offsets * seen_f, obstacle_rel_vel * seen_f, seen_f], dim=2)
    if slots is not None:
        obstacle_block = place_in_slots(obstacle_block, slots)
    features = torch.cat(
        [robot_pos, robot_vel, target_offsets, *other_robots, obstacle_block.reshape(n, -1, b)], dim=1
    )  # [N, F, B]
    # One 2-D transpose to the public layout is the cheapest way back to [B, N, F].
    return features.reshape(-1, b).t().contiguous().reshape(b, n, -1)


def observation_dim(n_robots: int, n_obstacles: int, neighbour_slots: int | None = None) -> int:
    """Size of :func:`build_observation`'s last dimension: ``6 + 4 (N - 1) + 5 M``, or ``6 + 5 K + 5 M`` with K
    ``neighbour_slots`` (the local layout)."""
    robots = 4 * (n_robots - 1) if neighbour_slots is None else 5 * neighbour_slots
    return 6 + robots + 5 * n_obstacles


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
