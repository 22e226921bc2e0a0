"""Structured-config schema: every key Hydra may compose, with its type and, where it has one, its default.

Registered in Hydra's ConfigStore as ``base_config`` and listed first in ``conf/config.yaml``'s defaults, so a
misspelled key or a value of the wrong type fails at compose time, naming the key.

The ``env`` and ``algorithm`` nodes are derived from :class:`~flock_torchrl.envs.config.FlockingConfig` and
:class:`~flock_torchrl.config.maddpg.MADDPGConfig` (their fields, types and defaults; non-frozen copies), which
are the one source of those defaults; ``conf/env`` and ``conf/algorithm`` only hold choices. The other groups'
values are choices (a replay, a network, an experiment's budget) and live in ``conf/``: their keys here are
``MISSING``, except the training logistics that every experiment shares.
"""
from __future__ import annotations

import dataclasses
import importlib
import inspect
import types
import typing
from dataclasses import dataclass, field
from typing import Any, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from flock_torchrl.config.maddpg import MADDPGConfig
from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.modules.sizes import NetworkSize, SetEncoderSize
from flock_torchrl.replay import RankBasedSampler

NUM_ENVS = 100  # (ours) arenas stepped together: with algorithm.update_every=100, one update round per env step


def _schema_type(hint: Any) -> Any:
    """The OmegaConf-friendly form of a dataclass field's type: ``X | None`` -> ``Optional[X]``, tuples -> lists."""
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        (inner,) = [arg for arg in args if arg is not type(None)]
        return Optional[_schema_type(inner)]
    if typing.get_origin(hint) is tuple:
        return List[args[0]]
    return hint


def derive_schema(config_class: type, name: str, extra: tuple = ()) -> type:
    """A mutable dataclass with ``config_class``'s fields, types and defaults (nested dataclasses derived too),
    plus ``extra`` fields given as ``(name, type, dataclasses.field(...))``.

    Examples:
        >>> Env = derive_schema(FlockingConfig, "Env")
        >>> Env().start_center, Env().reward.w_goal
        ([-0.8, 0.8], 1.0)
    """
    hints = typing.get_type_hints(config_class)
    specs = []
    for f in dataclasses.fields(config_class):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            nested = derive_schema(hint, f"{name}_{f.name}")
            specs.append((f.name, nested, field(default_factory=nested)))
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, tuple):
            specs.append((f.name, _schema_type(hint), field(default_factory=lambda value=default: list(value))))
        else:
            specs.append((f.name, _schema_type(hint), field(default=default)))
    return dataclasses.make_dataclass(name, [*extra, *specs])


EnvSchema = derive_schema(FlockingConfig, "EnvSchema", extra=(("num_envs", int, field(default=NUM_ENVS)),))
AlgorithmSchema = derive_schema(MADDPGConfig, "AlgorithmSchema", extra=(("name", str, field(default=MISSING)),))


NetworkSchema = derive_schema(NetworkSize, "NetworkSchema")  # the defaults: flock_torchrl/modules/sizes.py
SetEncoderSchema = derive_schema(SetEncoderSize, "SetEncoderSchema")  # model=deepsets's per-element encoders


@dataclass
class ModelSchema:
    """``name`` picks the networks: ``mlp`` (per-robot MLPs over the flat observation, the paper's), ``deepsets``
    (one permutation-invariant actor and critic for every robot, any number of robots) or ``local`` (the same
    actor on the local observation, and a critic that reads each robot's ``critic_neighbours`` nearest robots);
    ``actor`` / ``critic`` are the MLPs, or the heads on top of the pooled sets for the set models, which also
    need ``set_encoder``."""

    name: str = "mlp"
    actor: NetworkSchema = field(default_factory=NetworkSchema)  # type: ignore[valid-type]
    critic: NetworkSchema = field(default_factory=NetworkSchema)  # type: ignore[valid-type]
    set_encoder: Optional[SetEncoderSchema] = None  # type: ignore[valid-type]
    critic_neighbours: Optional[int] = None  # model=local only (conf/model/local.yaml sets it)


def derive_target_schema(target: type, name: str, arguments: tuple[str, ...]) -> type:
    """A dataclass node for ``hydra.utils.instantiate(node)``: ``_target_`` (``target``'s import path) and the
    constructor ``arguments`` of ``target``, with the types and defaults of its signature (``MISSING`` where it
    has none), so that the defaults live in the signature alone.

    Examples:
        >>> Sampler = derive_target_schema(RankBasedSampler, "Sampler", ("max_capacity", "alpha"))
        >>> Sampler._target_, Sampler().alpha
        ('flock_torchrl.replay.RankBasedSampler', 0.7)
    """
    parameters = inspect.signature(target.__init__).parameters
    hints = typing.get_type_hints(target.__init__)
    path = f"{target.__module__}.{target.__qualname__}"
    package = f"{target.__module__.rsplit('.', 1)[0]}.{target.__qualname__}"
    if getattr(importlib.import_module(package.rsplit(".", 1)[0]), target.__qualname__, None) is target:
        path = package  # the package that exports it, as the configs write it
    specs = [("_target_", str, field(default=path))]
    for argument in arguments:
        default = parameters[argument].default
        default = MISSING if default is inspect.Parameter.empty else default
        specs.append((argument, _schema_type(hints[argument]), field(default=default)))
    return dataclasses.make_dataclass(name, specs)


# ``replay/sampler: rank`` (the defaults list of conf/replay/rank.yaml): the keys a rank config sets or may override,
# with RankBasedSampler's own defaults. dtype and device (torch objects), merge_threshold (derived from the
# capacity) and the deprecated exact stay the sampler's business.
RankSamplerSchema = derive_target_schema(
    RankBasedSampler, "RankSamplerSchema",
    ("max_capacity", "alpha", "beta", "eps", "reduction", "normalize_by", "rerank_every"),
)  # fmt: skip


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
    """An experiment's budget (``conf/experiment/*.yaml``) and the logistics that every experiment shares."""

    episodes: int = MISSING
    eval_every: int = MISSING  # episodes between in-training evaluations
    eval_episodes: int = MISSING  # validation episodes of every in-training evaluation; best.pt is chosen on them
    checkpoint_every: int = MISSING
    keep_checkpoints: int = MISSING  # periodic checkpoints kept besides last.pt and best.pt (0 = none)
    figure_every: int = MISSING
    eval_seed: int = 1000  # (ours) in-training evaluation episodes; flock-eval uses eval.seed (123), its test set
    save_buffer: bool = True  # (ours) last.pt holds the replay buffer, so that a resumed run continues exactly
    # (ours) resume=D from a last.pt without its buffer (save_buffer=false) only when asked: the run then goes on
    # from an empty buffer, which is not the run it would have been
    resume_without_buffer: bool = False
    # (ours) a finished run's last.pt keeps the buffer, which only extending the run exactly (resume=D with more
    # train.episodes) needs; false in large sweeps, where each finished run would keep ~1 GB (N = 3, 10^6 transitions)
    final_buffer: bool = True
    save_best: bool = True  # (ours) keep checkpoints/best.pt, the policy of the best in-training evaluation
    # (ours) best = most quality-bar criteria met (success, CCBRR, CCBRO vs Olfati-Saber on the same episodes,
    # connectivity), then the closest misses, then the margin, then the return; 'return' ranks by the return
    # alone, which favoured crowded policies
    best_by: str = "bar"
    progress: bool = True  # a tqdm bar on stderr; false in sweeps and CI logs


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
    env: EnvSchema = field(default_factory=EnvSchema)  # type: ignore[valid-type]
    algorithm: AlgorithmSchema = field(default_factory=AlgorithmSchema)  # type: ignore[valid-type]
    model: ModelSchema = field(default_factory=ModelSchema)
    replay: ReplaySchema = field(default_factory=ReplaySchema)
    logger: LoggerSchema = field(default_factory=LoggerSchema)
    train: TrainSchema = field(default_factory=TrainSchema)
    eval: EvalSchema = field(default_factory=EvalSchema)


def register_configs() -> None:
    """Stores the schema as ``base_config`` and the rank sampler's node as ``replay/sampler: rank`` (idempotent)."""
    store = ConfigStore.instance()
    store.store(name="base_config", node=Config)
    store.store(group="replay/sampler", name="rank", node=RankSamplerSchema)
