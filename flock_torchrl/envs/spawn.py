"""Initial conditions: start lattice, target draw, obstacle draw with a clearance guarantee."""
from __future__ import annotations

import math

import torch

from flock_torchrl.envs.config import FlockingConfig

# Paper §V.A gives these three start positions for its three robots.
PAPER_START_N3 = ((-0.7, 0.7), (-0.7, 0.9), (-0.9, 0.7))


def start_positions(config: FlockingConfig, device: torch.device | str, dtype: torch.dtype) -> torch.Tensor:
    """``[N, 2]`` start positions: the paper's three for N = 3, else a square lattice around ``start_center``.

    The lattice is shifted, if needed, so that it lies inside the arena (large N).
    """
    n = config.n_robots
    if n == 3:
        return torch.tensor(PAPER_START_N3, device=device, dtype=dtype)
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    k = torch.arange(n, device=device)
    grid = torch.stack([(k % cols).to(dtype), -(k // cols).to(dtype)], dim=-1) * config.start_spacing
    grid = grid - grid.mean(0, keepdim=True) + torch.tensor(config.start_center, device=device, dtype=dtype)
    limit = config.arena_half_size - config.robot_radius
    span = max(cols, rows) * config.start_spacing
    if span > 2 * limit:
        raise ValueError(f"n_robots={n} with start_spacing={config.start_spacing} does not fit in the arena")
    low, high = grid.min(0).values, grid.max(0).values
    shift = (-limit - low).clamp_min(0) - (high - limit).clamp_min(0)
    return grid + shift


def draw_targets(count: int, config: FlockingConfig, generator: torch.Generator, device, dtype) -> torch.Tensor:
    """``[count, 2]`` targets uniform in ``[target_low, target_high]^2``."""
    u = torch.rand(count, 2, generator=generator, device=device, dtype=dtype)
    return config.target_low + (config.target_high - config.target_low) * u


def draw_obstacles(
    count: int,
    starts: torch.Tensor,
    targets: torch.Tensor,
    config: FlockingConfig,
    generator: torch.Generator,
    max_rounds: int = 1000,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Obstacle positions ``[count, M, 2]`` and velocities, redrawn until clear of the starts and the target.

    Every obstacle is at least ``spawn_clearance`` from every start position and ``target_clearance`` (as much
    more as the goal disk grows with N) from its env's target, so every episode is solvable. Redraws run on the whole batch at once (a loop over rounds, not envs).
    """
    m = config.num_obstacles
    device, dtype = starts.device, starts.dtype
    half = config.arena_half_size
    pos = torch.empty(count, m, 2, device=device, dtype=dtype)
    pending = torch.ones(count, m, dtype=torch.bool, device=device)
    for _ in range(max_rounds):
        candidates = (torch.rand(count, m, 2, generator=generator, device=device, dtype=dtype) * 2 - 1) * half
        pos = torch.where(pending.unsqueeze(-1), candidates, pos)
        to_starts = torch.cdist(pos, starts.expand(count, -1, -1)).min(-1).values
        to_target = torch.linalg.vector_norm(pos - targets.unsqueeze(1), dim=-1)
        pending = (to_starts < config.spawn_clearance) | (to_target < config.target_clearance)
        if not bool(pending.any()):
            break
    else:
        raise RuntimeError(f"could not place {m} obstacles with spawn_clearance={config.spawn_clearance}")
    if config.dynamic_obstacles:
        u = torch.rand(count, m, 2, generator=generator, device=device, dtype=dtype)
        vel = (u * 2 - 1) * config.obstacle_max_speed
    else:
        vel = torch.zeros_like(pos)
    return pos, vel
