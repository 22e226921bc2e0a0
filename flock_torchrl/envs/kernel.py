"""The simulator's tensor program: one step (and one observation) as pure functions of env-last tensors.

Keeping this free of TensorDict and Python state lets :class:`~flock_torchrl.envs.FlockingEnv` run it eagerly
or through ``torch.compile`` (``FlockingEnv(compile_kernel=True)``, or by default once a large batch has run
long enough: :class:`AutoCompile`), which fuses its few hundred small ops.
"""
from __future__ import annotations

import importlib.util
import logging
import shutil
import sys
from dataclasses import dataclass
from typing import Callable

import torch

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.envs.dynamics import confine_robots, integrate_robots, move_obstacles, planar_norm
from flock_torchrl.envs.perception import (
    build_observation,
    communication_graph,
    nearest_first,
    nearest_robots,
    pairwise_offsets,
    shared_perception,
)
from flock_torchrl.envs.rewards import reward_terms, weighted_reward

logger = logging.getLogger(__name__)

Stepper = Callable[..., tuple]


@dataclass(frozen=True)
class AutoCompile:
    """When ``FlockingEnv(compile_kernel=None)`` (the default) switches its step kernel to ``torch.compile``.

    The compile costs 6-16 s of wall time per (config, num_envs) in a process (up to 45 s with a cold inductor
    cache on a busy machine) and saves about 0.35 ms per step at 64 envs, 1.1-1.4 ms at 1024
    (``benchmarks/bench_env.py``, docs/benchmarks.md):
    it pays only for long runs of large batches, so the env steps eagerly first and switches once it has shown
    it is one.

    Examples:
        >>> from flock_torchrl.envs import FlockingEnv
        >>> FlockingEnv(num_envs=8, auto_compile=AutoCompile(min_envs=16))._compile_at_step is None  # too small
        True
    """

    min_envs: int = 256  # below this the saving per step is too small to earn the compile back in a training run
    after_steps: int = 20_000  # above the break-even measured at 1024 envs (<= 16 s / >= 1.1 ms: <= 15,000 steps)


@dataclass(frozen=True)
class WorldState:
    """The true state in the env-last layout: robots ``[N, 2, B]``, obstacles ``[M, 2, B]``, target ``[1, 2, B]``."""

    pos: torch.Tensor
    vel: torch.Tensor
    obstacle_pos: torch.Tensor
    obstacle_vel: torch.Tensor
    target: torch.Tensor


@dataclass(frozen=True)
class Topology:
    """Constant index tensors of a team of N robots."""

    others: torch.Tensor  # flat (i, j != i) pair indices, see perception.other_pair_index
    not_self: torch.Tensor  # [N, N, 1] bool
    other_mask: torch.Tensor  # [N, N, 1] float
    obstacle_pairs: tuple[torch.Tensor, torch.Tensor, torch.Tensor]  # perception.obstacle_pair_votes


def geometry(world: WorldState) -> dict[str, torch.Tensor]:
    robot_offsets = pairwise_offsets(world.pos, world.pos)
    obstacle_offsets = pairwise_offsets(world.pos, world.obstacle_pos)
    target_offsets = world.target - world.pos
    return {
        "target_offsets": target_offsets,
        "robot_offsets": robot_offsets,
        "obstacle_offsets": obstacle_offsets,
        "robot_dist": planar_norm(robot_offsets),
        "obstacle_dist": planar_norm(obstacle_offsets),
        "dist_to_target": planar_norm(target_offsets),
    }


def observe(world: WorldState, geo: dict[str, torch.Tensor], topology: Topology, config: FlockingConfig) -> torch.Tensor:
    """Observations ``[B, N, obs_dim]`` of the state ``world`` (with shared perception, Fig. 2)."""
    adjacency = communication_graph(geo["robot_dist"], config.rho_c, topology.not_self)
    seen = shared_perception(adjacency, geo["obstacle_dist"], config.rho_p)
    slots = nearest_first(geo["obstacle_dist"], seen, topology.obstacle_pairs) if config.obstacle_order == "nearest" else None
    k = config.observed_neighbours
    neighbours = None if k is None else nearest_robots(geo["robot_dist"], topology.not_self, k)
    return build_observation(
        world.pos, world.vel, geo["target_offsets"], geo["robot_offsets"], geo["obstacle_offsets"],
        world.obstacle_vel, seen, topology.others, slots, neighbours, k,
    )


def advance(
    world: WorldState, action: torch.Tensor, topology: Topology, config: FlockingConfig
) -> tuple[WorldState, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """One step: eq. (1) dynamics, walls, moving obstacles, then observation and rewards on the new state.

    Args:
        world: the state before the step.  action: forces ``[N, 2, B]`` (env-last).

    Returns:
        ``(new_world, observation [B, N, F], reward [B, N, 1], terms {name: [B, N, 1]})``.
    """
    pos, vel = integrate_robots(
        world.pos, world.vel, action, mass=config.robot_mass, dt=config.dt,
        max_accel=config.max_accel, max_speed=config.max_speed,
    )
    pos, confined_vel = confine_robots(pos, vel, config.arena_half_size, config.wall_zero_velocity)
    wall_impact = planar_norm(vel - confined_vel)  # [N, B]: speed the wall took away
    vel = confined_vel
    obstacle_pos, obstacle_vel = world.obstacle_pos, world.obstacle_vel
    if config.dynamic_obstacles and obstacle_pos.shape[0]:
        obstacle_pos, obstacle_vel = move_obstacles(obstacle_pos, obstacle_vel, config.dt, config.arena_half_size)
    new_world = WorldState(pos, vel, obstacle_pos, obstacle_vel, world.target)
    geo = geometry(new_world)
    terms = reward_terms(
        config, geo["dist_to_target"], geo["robot_dist"], topology.other_mask, geo["obstacle_dist"], world.vel, vel,
        wall_impact, geo["obstacle_offsets"], obstacle_vel,
    )
    reward = weighted_reward(terms, config.reward).T.unsqueeze(-1)
    terms_public = {key: value.T.unsqueeze(-1) for key, value in terms.items()}
    return new_world, observe(new_world, geo, topology, config), reward, terms_public


def make_stepper(topology: Topology, config: FlockingConfig, compile: bool = False):
    """``step(pos, vel, obstacle_pos, obstacle_vel, target, action) -> (pos, vel, obstacle_pos, obstacle_vel,
    observation, reward, terms)`` with the constants bound.

    Only tensors cross the function boundary, so a compiled step guards on nothing but their shapes
    (guarding on the config dataclass instead costs more than the fused kernel saves).
    """

    def step(pos, vel, obstacle_pos, obstacle_vel, target, action):  # noqa: ANN001, ANN202
        world, observation, reward, terms = advance(
            WorldState(pos, vel, obstacle_pos, obstacle_vel, target), action, topology, config
        )
        return world.pos, world.vel, world.obstacle_pos, world.obstacle_vel, observation, reward, terms

    return torch.compile(step, dynamic=False) if compile else step


_COMPILED_STEPPERS: dict[tuple, Stepper] = {}  # one compiled kernel per (config, num_envs, device, dtype)


def cached_compiled_stepper(
    topology: Topology, config: FlockingConfig, num_envs: int, device: torch.device, dtype: torch.dtype
) -> Stepper:
    """The compiled :func:`make_stepper` of this config and shape, made once per process.

    ``dynamic=False`` specialises the kernel to its shapes; a second env of the same config and ``num_envs``
    gets the same compiled function and so never recompiles.
    """
    key = _kernel_key(config, num_envs, device, dtype)
    if key not in _COMPILED_STEPPERS:
        _COMPILED_STEPPERS[key] = make_stepper(topology, config, compile=True)
    return _COMPILED_STEPPERS[key]


def is_cached(config: FlockingConfig, num_envs: int, device: torch.device, dtype: torch.dtype) -> bool:
    """Whether :func:`cached_compiled_stepper` already holds a kernel of this config and shape."""
    return _kernel_key(config, num_envs, device, dtype) in _COMPILED_STEPPERS


def _kernel_key(config: FlockingConfig, num_envs: int, device: torch.device, dtype: torch.dtype) -> tuple:
    return config, num_envs, str(device), dtype


def can_compile(device: torch.device) -> bool:
    """Whether ``torch.compile``'s inductor backend can build kernels here: a C++ compiler for the CPU, triton
    for CUDA, and not on Windows (where inductor's CPU support is partial)."""
    if sys.platform.startswith("win"):
        return False
    if device.type == "cuda":
        return importlib.util.find_spec("triton") is not None
    return device.type == "cpu" and any(shutil.which(cxx) for cxx in ("g++", "c++", "clang++"))
