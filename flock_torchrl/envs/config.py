"""Configuration of the flocking simulator (paper §III, §V.A; SPEC §2).

A single frozen dataclass holds every physical and reward constant. Hydra's
``env`` config group is validated against :class:`FlockingConfig` (it is also the
structured-config schema), so a misspelled key fails at compose time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

OBSTACLE_ORDERS = ("index", "nearest")

SCENARIOS: dict[str, tuple[int, bool]] = {
    # name: (default number of obstacles, obstacles move)
    "free": (0, False),
    "static": (5, False),
    "dynamic": (5, True),
}


@dataclass(frozen=True)
class RewardConfig:
    """Weights ω and constants r of eq. (12)-(17), and our additions (R^v, R^w, R^u, margins, collision costs,
    cap, look-ahead).

    The paper gives none of these values; the defaults live in ``conf/env/*.yaml``
    with the reasons for them. The values here are the same defaults so that the
    env can be built without Hydra.
    """

    w_goal: float = 1.0
    w_separation: float = 20.0
    w_cohesion: float = 10.0
    w_obstacle: float = 20.0
    w_smooth: float = 0.05
    w_consensus: float = 0.2
    w_wall: float = 2.0
    r_goal: float = 1.0
    r_avoid: float = 0.001
    r_comm: float = 0.01
    r_obstacle: float = 0.001
    separation_margin: float = 0.025
    cohesion_margin: float = 0.02
    obstacle_margin: float = 0.025
    collision_cost: float = 0.05
    obstacle_collision_cost: float = 0.05
    cohesion_cap: float | None = 0.05
    w_speed: float = 0.0
    speed_limit: float = 2.0
    obstacle_lookahead: float = 0.0

    def validate(self) -> None:
        if self.cohesion_cap is not None and not (math.isfinite(self.cohesion_cap) and self.cohesion_cap > 0):
            raise ValueError(f"reward.cohesion_cap must be null or a finite number > 0, got {self.cohesion_cap!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "cohesion_cap":
                continue
            if not math.isfinite(value):
                raise ValueError(f"reward.{f.name} must be finite, got {value!r}")
            if f.name.startswith("w_") and value < 0:
                raise ValueError(f"reward.{f.name} must be >= 0 (the paper's weights are positive), got {value!r}")
            if f.name.endswith("_margin") and value < 0:
                raise ValueError(f"reward.{f.name} must be >= 0 (it widens a safety distance), got {value!r}")
            if f.name.endswith("_cost") and value < 0:
                raise ValueError(f"reward.{f.name} must be >= 0 (it is a cost, taken off the reward), got {value!r}")
        if self.speed_limit <= 0:
            raise ValueError(f"reward.speed_limit must be > 0 (a speed in m/s), got {self.speed_limit!r}")
        if self.obstacle_lookahead < 0:
            raise ValueError(f"reward.obstacle_lookahead must be >= 0 (a time in seconds), got {self.obstacle_lookahead!r}")


@dataclass(frozen=True)
class FlockingConfig:
    """Every constant of the flocking task.

    Args:
        scenario: ``"free"``, ``"static"`` or ``"dynamic"``.
        n_robots: number of robots N (1 to at least 64).
        n_obstacles: number of obstacles M; ``None`` takes the scenario's default (0 / 5 / 5).
        dt: sampling period Δt of eq. (1).
        max_steps: episode length; the episode then ends with ``truncated=True``.
        obstacle_order: order of the obstacle blocks in each robot's observation: ``"index"`` (obstacle k in
            slot k, the paper's layout) or ``"nearest"`` (perceived obstacles nearest first, unseen ones last).
            The Hydra default (``conf/env/_base.yaml``) is ``"nearest"``; this class keeps ``"index"``, the
            layout of every checkpoint written before the option existed (their configs lack the key).
    """

    scenario: str = "static"
    n_robots: int = 3
    n_obstacles: int | None = None
    dt: float = 0.1
    max_steps: int = 60
    arena_half_size: float = 1.0
    robot_radius: float = 0.05
    robot_mass: float = 1.0
    max_accel: float = 2.0
    max_speed: float = 2.0
    obstacle_radius: float = 0.05
    obstacle_max_speed: float = 0.5
    rho_c: float = 0.2
    rho_n: float = 0.1
    rho_o: float = 0.1
    rho_p: float = 0.3
    rho_g: float = 0.125
    target_draw_radius: float = 0.1
    target_low: float = 0.8
    target_high: float = 1.0
    start_center: tuple[float, float] = (-0.8, 0.8)
    start_spacing: float = 0.15
    spawn_clearance: float = 0.15
    wall_zero_velocity: bool = True
    smooth_min_speed: float = 1e-6
    obstacle_order: str = "index"
    reward: RewardConfig = field(default_factory=RewardConfig)

    @property
    def num_obstacles(self) -> int:
        return SCENARIOS[self.scenario][0] if self.n_obstacles is None else self.n_obstacles

    @property
    def dynamic_obstacles(self) -> bool:
        return SCENARIOS[self.scenario][1]

    @property
    def max_force(self) -> float:
        return self.max_accel * self.robot_mass

    def validate(self) -> "FlockingConfig":
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; expected one of {sorted(SCENARIOS)}")
        if not isinstance(self.n_robots, int) or self.n_robots < 1:
            raise ValueError(f"n_robots must be an int >= 1, got {self.n_robots!r}")
        if self.n_obstacles is not None and (not isinstance(self.n_obstacles, int) or self.n_obstacles < 0):
            raise ValueError(f"n_obstacles must be an int >= 0 or None, got {self.n_obstacles!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps must be an int >= 1, got {self.max_steps!r}")
        positive = ("dt", "arena_half_size", "robot_mass", "max_accel", "max_speed", "rho_c", "rho_n",
                    "rho_o", "rho_p", "rho_g", "target_draw_radius", "start_spacing")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("robot_radius", "obstacle_radius", "obstacle_max_speed", "spawn_clearance", "smooth_min_speed"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.obstacle_order not in OBSTACLE_ORDERS:
            raise ValueError(f"unknown obstacle_order {self.obstacle_order!r}; expected one of {list(OBSTACLE_ORDERS)}")
        if self.rho_p <= self.rho_o:
            raise ValueError(f"rho_p ({self.rho_p}) must be > rho_o ({self.rho_o}): the paper requires ρ_p > ρ_o")
        if not (-self.arena_half_size <= self.target_low < self.target_high <= self.arena_half_size):
            raise ValueError(
                f"target area [{self.target_low}, {self.target_high}] must lie inside the arena "
                f"[-{self.arena_half_size}, {self.arena_half_size}]"
            )
        self.reward.validate()
        low, high, _ = self.penalty_thresholds
        if low > high:
            raise ValueError(
                f"reward margins leave no admissible robot spacing: rho_n + separation_margin = {low:g} > "
                f"rho_c - cohesion_margin = {high:g}"
            )
        return self

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "FlockingConfig":
        """Builds a config from a plain mapping (e.g. a Hydra ``DictConfig`` turned into a dict)."""
        values = dict(values)
        reward = values.pop("reward", None) or {}
        _reject_unknown(cls, values, "")
        if isinstance(reward, RewardConfig):
            reward_cfg = reward
        else:
            _reject_unknown(RewardConfig, reward, "reward.")
            reward_cfg = RewardConfig(**dict(reward))
        if "start_center" in values:
            values["start_center"] = tuple(values["start_center"])
        return cls(**values, reward=reward_cfg).validate()

    @property
    def penalty_thresholds(self) -> tuple[float, float, float]:
        """Where R^s, R^c and R^o start to penalise: ``(ρ_n + m_n, ρ_c - m_c, ρ_o + m_o)``."""
        r = self.reward
        return self.rho_n + r.separation_margin, self.rho_c - r.cohesion_margin, self.rho_o + r.obstacle_margin

    def replace(self, **changes: Any) -> "FlockingConfig":
        return replace(self, **changes).validate()


def _reject_unknown(config_class: type, values: Any, prefix: str) -> None:
    known = {f.name for f in fields(config_class)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown env config key(s) {[prefix + k for k in unknown]}; known: {sorted(known)}")
