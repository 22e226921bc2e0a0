"""Robot and obstacle kinematics: eq. (1) of the paper, explicit Euler, with the paper's clips.

All functions work on *env-last* tensors of shape ``[K, 2, B]`` (entity, coordinate, env): with the env
axis innermost, every broadcast in the simulator runs over contiguous memory. Broadcasting the usual
``[B, K, 2]`` layout leaves a stride-0 inner axis of size 2 and runs about 15x slower on CPU
(measured in ``benchmarks/bench_env.py``).
"""
from __future__ import annotations

import torch


def planar_norm(vectors: torch.Tensor) -> torch.Tensor:
    """Euclidean norm of env-last vectors ``[..., 2, B]`` -> ``[..., B]``."""
    return torch.hypot(vectors.select(-2, 0), vectors.select(-2, 1))


def clip_norm(vectors: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scales every vector in ``vectors[..., 2, B]`` down so that its norm is at most ``max_norm``."""
    norm = planar_norm(vectors).unsqueeze(-2)
    scale = (max_norm / norm.clamp_min(torch.finfo(vectors.dtype).tiny)).clamp_max(1.0)
    return vectors * scale


def integrate_robots(
    pos: torch.Tensor,
    vel: torch.Tensor,
    force: torch.Tensor,
    *,
    mass: float,
    dt: float,
    max_accel: float,
    max_speed: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One step of eq. (1): ``v' = v + F/m·dt`` and ``p' = p + v·dt`` (the position uses the *old* velocity).

    The acceleration norm is clipped to ``max_accel`` and the new speed to ``max_speed`` (paper §V.A).
    """
    accel = clip_norm(force / mass, max_accel)
    new_vel = clip_norm(vel + accel * dt, max_speed)
    new_pos = pos + vel * dt
    return new_pos, new_vel


def confine_robots(
    pos: torch.Tensor, vel: torch.Tensor, half_size: float, zero_outward_velocity: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Clamps robots to the arena ``[-half_size, half_size]^2``; optionally zeroes the outward velocity component."""
    clamped = pos.clamp(-half_size, half_size)
    if zero_outward_velocity:
        outward = (pos.abs() > half_size) & (pos * vel > 0)
        vel = vel.masked_fill(outward, 0.0)
    return clamped, vel


def move_obstacles(pos: torch.Tensor, vel: torch.Tensor, dt: float, half_size: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Moves obstacles at constant velocity; they bounce (mirror reflection) off the arena walls."""
    new_pos = pos + vel * dt
    outside = new_pos.abs() > half_size
    reflected = torch.sign(new_pos) * (2 * half_size) - new_pos
    return torch.where(outside, reflected, new_pos), torch.where(outside, -vel, vel)
