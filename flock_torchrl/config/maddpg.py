"""The settings of (PER-)MADDPG's updates and exploration, with their defaults and the reasons for them.

Paper §V.A and openai/maddpg's defaults unless marked (ours). The ``algorithm`` group's schema is derived from
:class:`MADDPGConfig` (:mod:`flock_torchrl.config.schema`); ``conf/algorithm/*.yaml`` only name the algorithm
and pick its replay.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any


@dataclass(frozen=True)
class NoiseConfig:
    """(ours) Additive Gaussian exploration in force units (|F| <= 2), annealed linearly.

    Examples:
        >>> NoiseConfig(anneal_fraction=-1.0).validate()
        Traceback (most recent call last):
        ...
        ValueError: noise.anneal_fraction must be in [0, 1] (a fraction of train.episodes), got -1.0
    """

    sigma_init: float = 1.0  # (ours) half the force bound: broad exploration at the start
    sigma_end: float = 0.05  # (ours) a little noise left for the rest of training
    anneal_fraction: float = 0.8  # (ours) the fraction of train.episodes over which sigma falls to sigma_end

    def validate(self, prefix: str = "noise.") -> NoiseConfig:
        """Raises ``ValueError`` naming the first field (as ``prefix + name``) whose value is out of range."""
        for name in ("sigma_init", "sigma_end"):
            value = getattr(self, name)
            if not (_is_number(value) and value >= 0):
                raise ValueError(f"{prefix}{name} must be a finite number >= 0 (a standard deviation), got {value!r}")
        if not (_is_number(self.anneal_fraction) and 0 <= self.anneal_fraction <= 1):
            raise ValueError(
                f"{prefix}anneal_fraction must be in [0, 1] (a fraction of train.episodes), "
                f"got {self.anneal_fraction!r}"
            )
        return self


UPDATE_MODES = ("sequential", "batched", "joint")


@dataclass(frozen=True)
class MADDPGConfig:
    """Every setting of MADDPG (Lowe et al. 2017) and of PER-MADDPG (paper Algorithm 1) but the replay.

    Examples:
        >>> MADDPGConfig().learning_starts == 1024 * 60
        True
        >>> MADDPGConfig.from_dict({"tau": 2.0})
        Traceback (most recent call last):
        ...
        ValueError: tau must be in (0, 1], got 2.0
    """

    gamma: float = 0.95  # paper §V.A / openai/maddpg: the discount
    tau: float = 0.01  # openai/maddpg: SoftUpdate theta' <- tau theta + (1 - tau) theta'
    actor_lr: float = 0.01  # paper §V.A / openai/maddpg
    critic_lr: float = 0.01  # paper §V.A / openai/maddpg
    lr_final_fraction: float = 1.0  # (ours) both rates decay linearly to this fraction; 1.0 = constant (the paper)
    batch_size: int = 1024  # paper §V.A / openai/maddpg
    update_every: int = 100  # openai/maddpg: one update round per 100 transitions, whatever env.num_envs is
    learning_starts: int = 61440  # openai/maddpg: 1024 * 60 transitions before the first update
    max_grad_norm: float | None = 0.5  # openai/maddpg's gradient clipping; None = unclipped
    fused_adam: bool = True  # (ours) Adam's fused kernel: the same update up to rounding, ~1 ms less per round on CPU
    # (ours) x10 openai/maddpg's 1e-3 * mean(pre-tanh^2): keeps tanh out of saturation, where the bang-bang start
    # broke the chain (docs/reward_design.md)
    actor_regularization: float = 0.01
    sample_per_agent: bool = True  # Algorithm 1: each robot draws its own sample (and updates its priorities)
    parameter_sharing: bool = False  # the paper's future work; off
    # (ours) "batched" steps the N robots in one stacked pass: the same per-robot loss (objectives/functional.py),
    # clipping and Adam steps as "sequential", but all N samples are drawn before the N priority updates (why that
    # does not matter: docs/replay.md); update rounds 1.3x faster on CPU. "sequential" is Algorithm 1 as written (robot
    # i samples, updates its priorities, steps, then robot i+1), the recipe of the shipped policies, and the only mode
    # with parameter_sharing (model=deepsets sets it). "joint" (shared set networks only, model=local sets it): one
    # critic and one actor step per round on every robot's rows of one batch (objectives/joint_update.py)
    update_mode: str = "batched"
    noise: NoiseConfig = field(default_factory=NoiseConfig)  # (ours) the exploration noise of the collection

    def validate(self, prefix: str = "") -> MADDPGConfig:
        """Raises ``ValueError`` naming the first key (as ``prefix + name``) whose value is not allowed."""
        unit_ranges = (("gamma", 0, 1, True), ("tau", 0, 1, False), ("lr_final_fraction", 0, 1, False))
        for name, low, high, closed in unit_ranges:
            value = getattr(self, name)
            inside = _is_number(value) and (low <= value if closed else low < value) and value <= high
            if not inside:
                raise ValueError(f"{prefix}{name} must be in {'[' if closed else '('}{low}, {high}], got {value!r}")
        for name in ("actor_lr", "critic_lr"):
            if not (_is_number(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{prefix}{name} must be a finite number > 0, got {getattr(self, name)!r}")
        for name in ("batch_size", "update_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{prefix}{name} must be an int >= 1, got {value!r}")
        if self.learning_starts < self.batch_size:
            raise ValueError(
                f"{prefix}learning_starts={self.learning_starts} must be >= {prefix}batch_size={self.batch_size}"
            )
        if self.max_grad_norm is not None and not (_is_number(self.max_grad_norm) and self.max_grad_norm > 0):
            raise ValueError(f"{prefix}max_grad_norm must be null or a finite number > 0, got {self.max_grad_norm!r}")
        if not (_is_number(self.actor_regularization) and self.actor_regularization >= 0):
            raise ValueError(f"{prefix}actor_regularization must be >= 0, got {self.actor_regularization!r}")
        if self.update_mode not in UPDATE_MODES:
            raise ValueError(f"{prefix}update_mode must be one of {list(UPDATE_MODES)}, got {self.update_mode!r}")
        if self.update_mode == "batched" and self.parameter_sharing:
            raise ValueError(f"{prefix}update_mode=batched does not support parameter_sharing=true; "
                             f"set {prefix}update_mode=sequential")
        if self.update_mode == "joint" and not self.parameter_sharing:
            raise ValueError(f"{prefix}update_mode=joint steps one shared actor and critic: it needs "
                             f"{prefix}parameter_sharing=true")
        if self.update_mode == "joint" and self.sample_per_agent:
            raise ValueError(f"{prefix}update_mode=joint steps every robot on one batch: set "
                             f"{prefix}sample_per_agent=false")
        self.noise.validate(f"{prefix}noise.")
        return self

    @classmethod
    def from_dict(cls, values: dict[str, Any], prefix: str = "") -> MADDPGConfig:
        """Builds and validates the settings from a mapping such as the ``algorithm`` group (its ``name`` is the
        choice of algorithm, not a setting, and is skipped); missing keys take the defaults above."""
        values = {key: value for key, value in dict(values).items() if key != "name"}
        noise = dict(values.pop("noise", None) or {})
        for config_class, given, where in ((cls, values, prefix), (NoiseConfig, noise, f"{prefix}noise.")):
            unknown = sorted(set(given) - {f.name for f in fields(config_class)})
            if unknown:
                raise ValueError(f"unknown algorithm config key(s) {[where + key for key in unknown]}")
        return cls(**values, noise=NoiseConfig(**noise)).validate(prefix)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
