"""The five reward terms of eq. (13)-(17), and an optional velocity-consensus term, on the state after a step.

The safety terms take their thresholds from the config with a *margin*: R^s penalises ``d_ij < ρ_n + m_n``,
R^c penalises ``d_ij > ρ_c - m_c`` and R^o penalises ``d_ik < ρ_o + m_o``. With all margins 0 these are the
paper's eq. (14)-(16) exactly; the metrics (CCBRR, CCBRO, connectivity) always use the bare ρ's. A margin
makes the penalty start before the violation that the metric counts (see ``RewardConfig`` in ``flock_torchrl/envs/config.py``).

Pairwise inputs have shape ``[N, K, *batch]`` (robot i, other entity k); the terms come out as
``[N, *batch]``, *unweighted*; :func:`weighted_reward` applies the weights ω of eq. (12).

Three terms are ours, not the paper's; with their weights at 0 the reward is the paper's eq. (12):

* R^v (:func:`consensus_term`), the velocity-matching part of Olfati-Saber's flocking protocol,
  ``-Σ_j ‖v_i - v_j‖``;
* R^w (:func:`wall_term`), ``-`` the speed a wall took from the robot on this step. Without it the arena's
  walls are a free brake: the policies learn to hit them at full speed next to a corner target.
* R^u (:func:`speed_term`), ``-max(0, ‖v_i‖ - v_soft)``, a soft speed limit. It was added to test whether the
  obstacle contacts came from robots too fast to turn away once an obstacle comes into view at ρ_p; they did
  not (docs/history/reward_rounds.md §8), and it is off by default.

``obstacle_lookahead`` (ours; 0 is eq. 16) makes R^o's linear penalty act on the *closest approach* within
the next τ seconds at the current relative velocity (:func:`closest_approach`), so an obstacle on a
collision course is penalised before it arrives, while the collision cost stays on the true distance.
"""
from __future__ import annotations

import torch

from flock_torchrl.envs.config import FlockingConfig, RewardConfig
from flock_torchrl.envs.dynamics import planar_norm
from flock_torchrl.envs.perception import pairwise_offsets

# The unweighted terms as reported under ``("agents", "info")`` every step, in the order of eq. (12) and ours after.
REWARD_TERM_KEYS = (
    "reward_goal", "reward_separation", "reward_cohesion", "reward_obstacle", "reward_smooth", "reward_consensus",
    "reward_wall", "reward_speed",
)


def goal_term(dist_to_target: torch.Tensor, rho_g: float, r_goal: float) -> torch.Tensor:
    """Eq. (13): ``r_goal`` inside the target radius ρ_g, ``-‖p_i - g‖`` outside."""
    return torch.where(dist_to_target <= rho_g, r_goal, -dist_to_target)


def _safety_per_pair(
    dist: torch.Tensor,
    threshold: float,
    r_safe: float,
    collision_distance: float,
    collision_cost: float,
    penalty_dist: torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. (14)/(16) per pair: ``r_safe`` if ``d ≥ threshold`` else ``-(threshold - d)``, minus ``collision_cost``
    where ``d < collision_distance``. ``penalty_dist``, if given, replaces ``d`` in the first part only."""
    linear_dist = dist if penalty_dist is None else penalty_dist
    per_pair = torch.where(linear_dist >= threshold, r_safe, linear_dist - threshold)
    if collision_cost:
        per_pair = per_pair - collision_cost * (dist < collision_distance).to(per_pair.dtype)
    return per_pair


def separation_term(
    robot_dist: torch.Tensor,
    other_mask: torch.Tensor,
    rho_n: float,
    r_avoid: float,
    collision_distance: float = 0.0,
    collision_cost: float = 0.0,
) -> torch.Tensor:
    """Eq. (14) summed over the other robots j: ``r_avoid`` if ``d_ij ≥ ρ_n`` else ``-(ρ_n - d_ij)``.

    ``collision_cost`` (ours; 0 is eq. 14) is taken off, on top, for each pair closer than
    ``collision_distance`` (the bare ρ_n that CCBRR counts). The linear penalty alone makes a shallow
    collision cheaper than the goal bonus of one more step inside the target disk.
    """
    return (_safety_per_pair(robot_dist, rho_n, r_avoid, collision_distance, collision_cost) * other_mask).sum(1)


def cohesion_term(
    robot_dist: torch.Tensor, other_mask: torch.Tensor, rho_c: float, r_comm: float, cap: float | None = None,
    neighbours: int | None = None,
) -> torch.Tensor:
    """Eq. (15) summed over the other robots j: ``r_comm`` if ``d_ij ≤ ρ_c`` else ``-(d_ij - ρ_c)``.

    ``cap`` (ours; ``None`` is the paper's eq. 15) bounds the penalty of one pair at ``-cap``, so a scattered
    flock early in training does not drown the goal signal while a weight high enough to hold the chain
    is used. ``neighbours`` (ours; ``None`` or ``N - 1`` is eq. 15) sums over robot i's ``neighbours`` nearest
    others only (:func:`flock_torchrl.envs.scaling.cohesion_neighbours`): all-pairs cohesion within ρ_c and
    separation cannot both hold for more than a handful of robots.
    """
    excess = robot_dist - rho_c
    if cap is not None:
        excess = excess.clamp_max(cap)
    per_pair = torch.where(robot_dist <= rho_c, r_comm, -excess)
    return (per_pair * nearest_others(robot_dist, other_mask, neighbours)).sum(1)


def nearest_others(robot_dist: torch.Tensor, other_mask: torch.Tensor, k: int | None) -> torch.Tensor:
    """``other_mask`` ``[N, N, 1]`` kept only for robot i's ``k`` nearest others j (ties kept), ``[N, N, B]``.

    ``k=None`` or ``k ≥ N - 1`` returns ``other_mask`` itself (all others).
    """
    n = robot_dist.shape[0]
    if k is None or k >= n - 1:
        return other_mask
    if k < 1:
        raise ValueError(f"the number of cohesion neighbours must be >= 1 for {n} robots, got {k}")
    others = robot_dist.masked_fill(other_mask == 0, float("inf"))
    # along a contiguous last dim kthvalue takes ~0.6x the time it takes along the middle one (the same values)
    kth = others.transpose(1, 2).contiguous().kthvalue(k, dim=-1).values.unsqueeze(1)  # [N, 1, B]
    return other_mask * (others <= kth).to(other_mask.dtype)


def obstacle_term(
    obstacle_dist: torch.Tensor,
    rho_o: float,
    r_obstacle: float,
    collision_distance: float = 0.0,
    collision_cost: float = 0.0,
    penalty_dist: torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. (16) summed over obstacles: ``r_obstacle`` if ``d_ik ≥ ρ_o`` else ``-(ρ_o - d_ik)``.

    ``collision_cost`` as in :func:`separation_term`, for pairs closer than the bare ρ_o (CCBRO).
    ``penalty_dist`` (ours), if given, replaces ``d_ik`` in the linear part, e.g. the closest approach ahead;
    the collision cost always uses the true ``obstacle_dist``.
    """
    return _safety_per_pair(obstacle_dist, rho_o, r_obstacle, collision_distance, collision_cost, penalty_dist).sum(1)


def closest_approach(offsets: torch.Tensor, relative_velocity: torch.Tensor, horizon: float) -> torch.Tensor:
    """``min_{0 ≤ s ≤ horizon} ‖r + s u‖`` for offsets ``r`` and relative velocities ``u`` (``[N, K, 2, B]``).

    The distance a pair reaches within ``horizon`` seconds if both keep their velocities; at ``horizon`` 0
    it is ``‖r‖``.
    """
    closing = -(offsets * relative_velocity).sum(-2, keepdim=True)
    speed_sq = (relative_velocity * relative_velocity).sum(-2, keepdim=True)
    time_of_closest = (closing / speed_sq.clamp_min(1e-12)).clamp(0.0, horizon)
    return planar_norm(offsets + time_of_closest * relative_velocity)


def smooth_term(vel_before: torch.Tensor, vel_after: torch.Tensor, min_speed: float) -> torch.Tensor:
    """Eq. (17): ``-arccos`` of the cosine between ``v^t`` and ``v^{t+1}`` (env-last ``[N, 2, B]``).

    The term is 0 when either speed is below ``min_speed`` (the angle is undefined there).
    """
    speed_before = planar_norm(vel_before)
    speed_after = planar_norm(vel_after)
    speeds = speed_before * speed_after
    moving = (speed_before >= min_speed) & (speed_after >= min_speed)
    dot = (vel_before * vel_after).sum(-2)
    cosine = (dot / torch.where(moving, speeds, 1.0)).clamp(-1.0, 1.0)
    return torch.where(moving, -torch.arccos(cosine), 0.0)


def consensus_term(vel_after: torch.Tensor, other_mask: torch.Tensor) -> torch.Tensor:
    """R^v (ours): ``-Σ_{j≠i} ‖v_i - v_j‖`` over all other robots, from env-last velocities ``[N, 2, B]``.

    All pairs, not only communication neighbours, so that leaving the chain never lowers the penalty.
    """
    relative_speed = planar_norm(pairwise_offsets(vel_after, vel_after))  # [N, N, B]
    return -(relative_speed * other_mask).sum(1)


def wall_term(wall_impact: torch.Tensor) -> torch.Tensor:
    """R^w (ours): ``-`` the speed ``[N, B]`` the arena wall removed from each robot on this step."""
    return -wall_impact


def speed_term(vel_after: torch.Tensor, speed_limit: float) -> torch.Tensor:
    """R^u (ours): ``-max(0, ‖v_i‖ - speed_limit)`` from env-last velocities ``[N, 2, B]``."""
    return -(planar_norm(vel_after) - speed_limit).clamp_min(0.0)


def reward_terms(
    config: FlockingConfig,
    dist_to_target: torch.Tensor,
    robot_dist: torch.Tensor,
    other_mask: torch.Tensor,
    obstacle_dist: torch.Tensor,
    vel_before: torch.Tensor,
    vel_after: torch.Tensor,
    wall_impact: torch.Tensor,
    obstacle_offsets: torch.Tensor,
    obstacle_vel: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """All eight unweighted terms, keyed as they are reported under ``("agents", "info")``.

    ``obstacle_offsets`` ``[N, M, 2, B]`` and the obstacles' velocities ``[M, 2, B]`` feed the look-ahead of R^o.
    """
    r = config.reward
    rho_n, rho_c, rho_o = config.penalty_thresholds
    obstacle_ahead = None
    if r.obstacle_lookahead > 0:
        relative_velocity = obstacle_vel.unsqueeze(0) - vel_after.unsqueeze(1)
        obstacle_ahead = closest_approach(obstacle_offsets, relative_velocity, r.obstacle_lookahead)
    return {
        "reward_goal": goal_term(dist_to_target, config.goal_radius, r.r_goal),
        "reward_separation": separation_term(
            robot_dist, other_mask, rho_n, r.r_avoid, config.rho_n, r.collision_cost
        ),
        "reward_cohesion": cohesion_term(robot_dist, other_mask, rho_c, r.r_comm, r.cohesion_cap,
                                         config.cohesion_neighbours),
        "reward_obstacle": obstacle_term(
            obstacle_dist, rho_o, r.r_obstacle, config.rho_o, r.obstacle_collision_cost, obstacle_ahead
        ),
        "reward_smooth": smooth_term(vel_before, vel_after, config.smooth_min_speed),
        "reward_consensus": consensus_term(vel_after, other_mask),
        "reward_wall": wall_term(wall_impact),
        "reward_speed": speed_term(vel_after, r.speed_limit),
    }


def weighted_reward(terms: dict[str, torch.Tensor], weights: RewardConfig) -> torch.Tensor:
    """Eq. (12): ``ω_g R^g + ω_s R^s + ω_c R^c + ω_o R^o + ω_p R^p``, plus ``ω_v R^v + ω_w R^w + ω_u R^u`` (ours)."""
    return (
        weights.w_goal * terms["reward_goal"]
        + weights.w_separation * terms["reward_separation"]
        + weights.w_cohesion * terms["reward_cohesion"]
        + weights.w_obstacle * terms["reward_obstacle"]
        + weights.w_smooth * terms["reward_smooth"]
        + weights.w_consensus * terms["reward_consensus"]
        + weights.w_wall * terms["reward_wall"]
        + weights.w_speed * terms["reward_speed"]
    )
