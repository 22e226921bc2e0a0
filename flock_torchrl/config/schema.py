"""Structured-config schemas: every key Hydra may compose, with its type.

Registered in Hydra's ConfigStore as ``base_config`` and listed first in ``conf/config.yaml``'s defaults,
so a misspelled key or a value of the wrong type fails at compose time, naming the key. The values live
in ``conf/``; here every field is ``MISSING`` or ``None`` so there is one place for each default.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class RewardSchema:
    w_goal: float = MISSING
    w_separation: float = MISSING
    w_cohesion: float = MISSING
    w_obstacle: float = MISSING
    w_smooth: float = MISSING
    w_consensus: float = MISSING
    w_wall: float = MISSING
    r_goal: float = MISSING
    r_avoid: float = MISSING
    r_comm: float = MISSING
    r_obstacle: float = MISSING
    separation_margin: float = MISSING
    cohesion_margin: float = MISSING
    obstacle_margin: float = MISSING
    collision_cost: float = MISSING
    obstacle_collision_cost: float = MISSING
    cohesion_cap: Optional[float] = None
    w_speed: float = MISSING
    speed_limit: float = MISSING
    obstacle_lookahead: float = MISSING


@dataclass
class EnvSchema:
    scenario: str = MISSING
    num_envs: int = MISSING
    n_robots: int = MISSING
    n_obstacles: Optional[int] = None
    dt: float = MISSING
    max_steps: int = MISSING
    arena_half_size: float = MISSING
    robot_radius: float = MISSING
    robot_mass: float = MISSING
    max_accel: float = MISSING
    max_speed: float = MISSING
    obstacle_radius: float = MISSING
    obstacle_max_speed: float = MISSING
    rho_c: float = MISSING
    rho_n: float = MISSING
    rho_o: float = MISSING
    rho_p: float = MISSING
    rho_g: float = MISSING
    target_draw_radius: float = MISSING
    target_low: float = MISSING
    target_high: float = MISSING
    start_center: list[float] = MISSING
    start_spacing: float = MISSING
    spawn_clearance: float = MISSING
    wall_zero_velocity: bool = MISSING
    smooth_min_speed: float = MISSING
    obstacle_order: str = MISSING
    reward: RewardSchema = field(default_factory=RewardSchema)


@dataclass
class NoiseSchema:
    sigma_init: float = MISSING
    sigma_end: float = MISSING
    anneal_fraction: float = MISSING


@dataclass
class AlgorithmSchema:
    name: str = MISSING
    gamma: float = MISSING
    tau: float = MISSING
    actor_lr: float = MISSING
    critic_lr: float = MISSING
    lr_final_fraction: float = MISSING
    batch_size: int = MISSING
    update_every: int = MISSING
    learning_starts: int = MISSING
    max_grad_norm: Optional[float] = None
    fused_adam: bool = MISSING
    actor_regularization: float = MISSING
    sample_per_agent: bool = MISSING
    parameter_sharing: bool = MISSING
    update_mode: str = MISSING
    noise: NoiseSchema = field(default_factory=NoiseSchema)


@dataclass
class NetworkSchema:
    depth: int = MISSING
    num_cells: int = MISSING
    activation: str = MISSING


@dataclass
class ModelSchema:
    actor: NetworkSchema = field(default_factory=NetworkSchema)
    critic: NetworkSchema = field(default_factory=NetworkSchema)


@dataclass
class ReplaySchema:
    name: str = MISSING
    capacity: int = MISSING
    prioritized: bool = MISSING
    beta_final: Optional[float] = None
    sampler: Any = MISSING


@dataclass
class LoggerSchema:
    backend: str = MISSING


@dataclass
class TrainSchema:
    episodes: int = MISSING
    eval_every: int = MISSING
    eval_episodes: int = MISSING
    eval_seed: int = MISSING
    checkpoint_every: int = MISSING
    keep_checkpoints: int = MISSING
    save_buffer: bool = MISSING
    save_best: bool = MISSING
    best_by: str = MISSING
    figure_every: int = MISSING
    progress: bool = MISSING


@dataclass
class EvalSchema:
    episodes: int = MISSING
    seed: int = MISSING
    num_envs: int = MISSING
    gif: bool = MISSING
    output_dir: Optional[str] = None


@dataclass
class Config:
    """The whole composed config of ``flock-train`` and ``flock-eval``."""

    seed: int = MISSING
    device: str = MISSING
    resume: Optional[str] = None
    checkpoint: Optional[str] = None
    policy: str = MISSING
    num_threads: Optional[int] = None
    experiment_name: str = MISSING
    env: EnvSchema = field(default_factory=EnvSchema)
    algorithm: AlgorithmSchema = field(default_factory=AlgorithmSchema)
    model: ModelSchema = field(default_factory=ModelSchema)
    replay: ReplaySchema = field(default_factory=ReplaySchema)
    logger: LoggerSchema = field(default_factory=LoggerSchema)
    train: TrainSchema = field(default_factory=TrainSchema)
    eval: EvalSchema = field(default_factory=EvalSchema)


def register_configs() -> None:
    """Stores the schema as ``base_config`` (idempotent)."""
    ConfigStore.instance().store(name="base_config", node=Config)
