"""Configuration of the flocking simulator (paper §III, §V.A).

Two frozen dataclasses hold every physical and reward constant with its default and the reason for it: they are
the one source of these defaults. Hydra's ``env`` group schema is derived from them
(:mod:`flock_torchrl.config.schema`), so a misspelled key or a wrong type fails at compose time, and the YAML
files under ``conf/env/`` only choose a scenario and a reward preset. Values the paper does not give are marked
(ours).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable

from flock_torchrl.envs.scaling import cohesion_neighbours, goal_radius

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

    The paper gives none of these values. The defaults are the ``tuned`` reward preset (``env/reward=tuned``),
    chosen in ``docs/reward_design.md``: with the paper's linear penalties starting exactly at rho_n / rho_c
    (margins 0, w_separation 10) the policies reach the target but crowd in it (CCBRR 13-20 pair-steps per
    episode) and lose the chain at the start (connectivity 0.87-0.93); the margins make each penalty start
    before the violation that is counted. ``conf/env/reward/`` holds the other presets as differences from these.

    Examples:
        >>> RewardConfig().w_separation
        20.0
        >>> RewardConfig(w_goal=-1.0).validate()
        Traceback (most recent call last):
        ...
        ValueError: reward.w_goal must be >= 0 (the paper's weights are positive), got -1.0
    """

    w_goal: float = 1.0  # R^g in [-2.8, r_goal] per step: the main signal
    w_separation: float = 20.0  # slope 20 per metre inside rho_n + margin: a 0.01 m intrusion costs 0.2 per step
    w_cohesion: float = 10.0  # with cohesion_cap: up to 0.5 per pair and step; uncapped, 4 and more slowed reaching
    w_obstacle: float = 20.0  # as for separation
    w_smooth: float = 0.05  # R^p is up to pi per step; small so that braking at the target is not punished
    w_consensus: float = 0.2  # (ours) R^v = -sum_j |v_i - v_j|, Olfati-Saber's velocity matching; 0 = eq. (12)
    w_wall: float = 2.0  # (ours) R^w = -(speed the wall took away): without it policies brake on the walls
    r_goal: float = 1.0  # bonus per step inside rho_g; a jump from -0.125 to +1 marks arrival clearly
    # The paper's r_avoid / r_comm / r_obstacle are paid per safe pair on every step. Times the weights they add a
    # constant offset per step (0.05 x 10 x 7 pairs = 3.5 with 5 obstacles) that dwarfs the goal term's signal in
    # the returns; kept tiny so that they only mark the safe side.
    r_avoid: float = 0.001  # per robot pair outside rho_n (+ margin)
    r_comm: float = 0.01  # per robot pair inside rho_c (- margin)
    r_obstacle: float = 0.001  # per robot-obstacle pair outside rho_o (+ margin)
    # Margins (metres) added to the safety distances inside the reward only (the metrics use the bare rho's);
    # 0 everywhere is the paper's eq. (14)-(16).
    separation_margin: float = 0.025  # the largest that fits 3 robots within rho_g of a corner target unpenalised
    cohesion_margin: float = 0.02  # robots aim for <= 0.18 apart, so drift does not break the 0.2 chain
    obstacle_margin: float = 0.025  # as for separation; 0.05 squeezed the free space near targets with obstacles
    collision_cost: float = 0.05  # (ours) extra R^s cost inside the bare rho_n: x w_separation = 1 per pair-step
    obstacle_collision_cost: float = 0.05  # (ours) the same for R^o and the bare rho_o (what CCBRO counts)
    cohesion_cap: float | None = 0.05  # (ours) metres of excess per pair R^c penalises at most; None = eq. (15)
    w_speed: float = 0.0  # (ours) R^u = -max(0, |v_i| - speed_limit); 1 m/s caps did not cut obstacle contacts
    speed_limit: float = 2.0  # (ours) m/s where R^u starts
    obstacle_lookahead: float = 0.0  # (ours) s: R^o on the closest approach within this horizon; 0 = eq. (16)

    def validate(self, prefix: str = "reward.") -> RewardConfig:
        """Raises ``ValueError`` naming the first field (as ``prefix + name``) whose value is out of range."""
        if self.cohesion_cap is not None and not (
            _is_number(self.cohesion_cap) and math.isfinite(self.cohesion_cap) and self.cohesion_cap > 0
        ):
            raise ValueError(f"{prefix}cohesion_cap must be null or a finite number > 0, got {self.cohesion_cap!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "cohesion_cap":
                continue
            if not (_is_number(value) and math.isfinite(value)):
                raise ValueError(f"{prefix}{f.name} must be finite (an int or float), got {value!r}")
            if f.name.startswith("w_") and value < 0:
                raise ValueError(f"{prefix}{f.name} must be >= 0 (the paper's weights are positive), got {value!r}")
            if f.name.endswith("_margin") and value < 0:
                raise ValueError(f"{prefix}{f.name} must be >= 0 (it widens a safety distance), got {value!r}")
            if f.name.endswith("_cost") and value < 0:
                raise ValueError(f"{prefix}{f.name} must be >= 0 (it is a cost, taken off the reward), got {value!r}")
        if self.speed_limit <= 0:
            raise ValueError(f"{prefix}speed_limit must be > 0 (a speed in m/s), got {self.speed_limit!r}")
        if self.obstacle_lookahead < 0:
            raise ValueError(
                f"{prefix}obstacle_lookahead must be >= 0 (a time in seconds), got {self.obstacle_lookahead!r}"
            )
        return self


@dataclass(frozen=True)
class FlockingConfig:
    """Every constant of the flocking task (paper §III and §V.A unless marked (ours)).

    ``scenario`` is ``"free"``, ``"static"`` or ``"dynamic"``; ``n_obstacles=None`` takes the scenario's default
    (0 / 5 / 5). ``obstacle_order`` is the order of the obstacle blocks in each robot's observation: ``"nearest"``
    (perceived obstacles nearest first, unseen ones last; the training default) or ``"index"`` (obstacle k in
    slot k, the paper's layout, and that of checkpoints of format version 1 whose config lacks the key: they are
    migrated on load, see :func:`flock_torchrl.checkpoint.migrate`). ``observed_neighbours`` chooses the other
    robots' part: every other robot (``None``, the paper's) or the ``K`` nearest (a local observation of a size
    independent of N, :func:`flock_torchrl.envs.perception.nearest_robots`).

    Examples:
        >>> FlockingConfig(scenario="free").num_obstacles
        0
        >>> FlockingConfig().replace(n_robots=0)
        Traceback (most recent call last):
        ...
        ValueError: n_robots must be an int >= 1, got 0
    """

    scenario: str = "static"  # the paper's second scenario; conf/env/<scenario>.yaml chooses it for Hydra
    n_robots: int = 3  # paper §V.A: three robots
    n_obstacles: int | None = None  # None -> the scenario's default (0 free, 5 static / dynamic)
    dt: float = 0.1  # (ours) sampling period of eq. (1); MPE's default
    max_steps: int = 60  # paper: 60 steps per episode, then truncated
    arena_half_size: float = 1.0  # paper: a square of side 2 centred at the origin
    robot_radius: float = 0.05  # paper §V.A
    robot_mass: float = 1.0  # paper §V.A
    max_accel: float = 2.0  # paper §V.A: the bound on the control input u_i
    max_speed: float = 2.0  # paper §V.A
    obstacle_radius: float = 0.05  # paper §V.A
    obstacle_max_speed: float = 0.5  # paper: dynamic obstacles' velocities uniform in (-0.5, 0.5)^2
    rho_c: float = 0.2  # paper: communication range
    rho_n: float = 0.1  # paper: robot-robot safety distance
    rho_o: float = 0.1  # paper: robot-obstacle safety distance
    rho_p: float = 0.3  # (ours) obstacle perception range; the paper only requires rho_p > rho_o
    rho_g: float = 0.125  # paper: reward / success radius of the target for three robots; goal_radius scales it
    # (ours) the spacing the goal disk must hold N robots at: rho_n plus the tuned 0.025 separation margin. With it
    # goal_radius is rho_g for N <= 3 and grows with N (flock_torchrl.envs.scaling)
    goal_spacing: float = 0.125
    target_draw_radius: float = 0.1  # the target disk as drawn in the paper's figures
    target_low: float = 0.8  # paper: targets drawn in the corner square [0.8, 1]^2
    target_high: float = 1.0  # the corner square's upper bound
    start_center: tuple[float, float] = (-0.8, 0.8)  # (ours) centre of the start lattice when n_robots != 3
    start_spacing: float = 0.15  # (ours) lattice spacing, > rho_n
    spawn_clearance: float = 0.15  # (ours) obstacles are redrawn if closer than this to a start or the target
    wall_zero_velocity: bool = True  # (ours) robots hitting a wall lose their outward velocity
    smooth_min_speed: float = 1e-6  # R^p is 0 below this speed (the turning angle is undefined)
    # (ours) nearest: one slot learns to avoid whichever obstacle is closest; at 20k episodes it cut CCBRO by 15-20%
    # at the same success (docs/history/reward_rounds.md §9). index: obstacle k in slot k, the paper's fixed layout.
    obstacle_order: str = "nearest"
    # (ours) None: robot i observes every other robot, ids increasing (the paper's layout, 4 (N - 1) features). K:
    # its K nearest other robots, nearest first, 5 features each (relative position, relative velocity, a present
    # flag; zeros in the slots of a flock with fewer than K others): an observation whose size does not grow with N
    observed_neighbours: int | None = None
    reward: RewardConfig = field(default_factory=RewardConfig)  # eq. (12)-(17): the tuned preset's weights

    @property
    def num_obstacles(self) -> int:
        """The effective number of obstacles: ``n_obstacles``, or the scenario's default when it is ``None``."""
        return SCENARIOS[self.scenario][0] if self.n_obstacles is None else self.n_obstacles

    @property
    def goal_radius(self) -> float:
        """ρ_g(N): the reward and success radius of the target for ``n_robots`` (``rho_g`` for N ≤ 3), the radius
        that holds N robots ``goal_spacing`` apart next to a corner (:func:`flock_torchrl.envs.scaling.goal_radius`)."""
        return goal_radius(self.n_robots, self.goal_spacing, self.rho_g)

    @property
    def target_clearance(self) -> float:
        """How far obstacles spawn from the target: ``spawn_clearance``, widened by as much as the goal disk grows
        with N, so the room between the goal disk and the nearest obstacle is the same for every N."""
        return self.spawn_clearance + (self.goal_radius - self.rho_g)  # exactly spawn_clearance for N <= 3

    @property
    def cohesion_neighbours(self) -> int:
        """How many of its nearest others each robot's cohesion reward reads: all ``N - 1`` for N ≤ 3, ``⌈N/2⌉``
        above (:func:`flock_torchrl.envs.scaling.cohesion_neighbours`)."""
        return cohesion_neighbours(self.n_robots)

    @property
    def dynamic_obstacles(self) -> bool:
        return SCENARIOS[self.scenario][1]

    @property
    def max_force(self) -> float:
        return self.max_accel * self.robot_mass

    def validate(self, prefix: str = "") -> FlockingConfig:
        """Raises ``ValueError`` naming the first key (as ``prefix + name``) whose value is not allowed."""
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown {prefix}scenario {self.scenario!r}; expected one of {sorted(SCENARIOS)}")
        _check_int(self.n_robots, f"{prefix}n_robots", 1)
        if self.n_obstacles is not None:
            _check_int(self.n_obstacles, f"{prefix}n_obstacles", 0, "or None")
        _check_int(self.max_steps, f"{prefix}max_steps", 1)
        for name in ("dt", "arena_half_size", "robot_mass", "max_accel", "max_speed", "rho_c", "rho_n",
                     "rho_o", "rho_p", "rho_g", "goal_spacing", "target_draw_radius", "start_spacing"):
            _check_number(getattr(self, name), f"{prefix}{name}", "> 0", lambda v: v > 0)
        for name in ("robot_radius", "obstacle_radius", "obstacle_max_speed", "spawn_clearance", "smooth_min_speed"):
            _check_number(getattr(self, name), f"{prefix}{name}", ">= 0", lambda v: v >= 0)
        if not (isinstance(self.start_center, (tuple, list)) and len(self.start_center) == 2
                and all(_is_number(v) and math.isfinite(v) for v in self.start_center)):
            raise ValueError(f"{prefix}start_center must be 2 finite numbers (x, y), got {self.start_center!r}")
        if not isinstance(self.wall_zero_velocity, bool):
            raise ValueError(f"{prefix}wall_zero_velocity must be a bool, got {self.wall_zero_velocity!r}")
        if not isinstance(self.reward, RewardConfig):
            raise ValueError(f"{prefix}reward must be a RewardConfig (FlockingConfig.from_dict builds one from a "
                             f"dict), got {self.reward!r}")
        if self.obstacle_order not in OBSTACLE_ORDERS:
            raise ValueError(
                f"unknown {prefix}obstacle_order {self.obstacle_order!r}; expected one of {list(OBSTACLE_ORDERS)}"
            )
        if self.observed_neighbours is not None:
            _check_int(self.observed_neighbours, f"{prefix}observed_neighbours", 1, "or None")
        if self.rho_p <= self.rho_o:
            raise ValueError(
                f"{prefix}rho_p ({self.rho_p}) must be > rho_o ({self.rho_o}): the paper requires ρ_p > ρ_o"
            )
        if not (-self.arena_half_size <= self.target_low < self.target_high <= self.arena_half_size):
            raise ValueError(
                f"{prefix}target area [{self.target_low}, {self.target_high}] must lie inside the arena "
                f"[-{self.arena_half_size}, {self.arena_half_size}]"
            )
        self.reward.validate(f"{prefix}reward.")
        low, high, _ = self.penalty_thresholds
        if low > high:
            raise ValueError(
                f"{prefix}reward margins leave no admissible robot spacing: rho_n + separation_margin = {low:g} > "
                f"rho_c - cohesion_margin = {high:g}"
            )
        return self

    @classmethod
    def from_dict(cls, values: dict[str, Any], prefix: str = "") -> FlockingConfig:
        """Builds and validates a config from a plain mapping (e.g. a Hydra ``DictConfig`` turned into a dict);
        missing keys take the defaults above, errors name a key as ``prefix + name``."""
        values = dict(values)
        reward = values.pop("reward", None) or {}
        _reject_unknown(cls, values, prefix)
        if isinstance(reward, RewardConfig):
            reward_cfg = reward
        else:
            _reject_unknown(RewardConfig, reward, f"{prefix}reward.")
            reward_cfg = RewardConfig(**dict(reward))
        if "start_center" in values:
            values["start_center"] = tuple(values["start_center"])
        return cls(**values, reward=reward_cfg).validate(prefix)

    @property
    def penalty_thresholds(self) -> tuple[float, float, float]:
        """Where R^s, R^c and R^o start to penalise: ``(ρ_n + m_n, ρ_c - m_c, ρ_o + m_o)``."""
        r = self.reward
        return self.rho_n + r.separation_margin, self.rho_c - r.cohesion_margin, self.rho_o + r.obstacle_margin

    def replace(self, **changes: Any) -> FlockingConfig:
        return replace(self, **changes).validate()


def _check_int(value: Any, key: str, low: int, alternative: str = "") -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{key} must be an int >= {low}{' ' + alternative if alternative else ''}, got {value!r}")


def _is_number(value: Any) -> bool:
    """An int or a float, not a bool (``True`` is an int to Python, never a length or a weight here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_number(value: Any, key: str, bound: str, holds: Callable[[float], bool]) -> None:
    if not (_is_number(value) and math.isfinite(value) and holds(value)):
        raise ValueError(f"{key} must be a finite number {bound}, got {value!r}")


def _reject_unknown(config_class: type, values: Any, prefix: str) -> None:
    known = {f.name for f in fields(config_class)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown env config key(s) {[prefix + k for k in unknown]}; known: {sorted(known)}")
