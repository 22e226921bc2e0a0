"""Checks of composed values that a type alone cannot express (choices, ranges, cross-group limits), naming the key.

The ranges of the env and algorithm settings live with their dataclasses (``FlockingConfig.validate``,
``MADDPGConfig.validate``); this module runs them on the composed groups and checks the rest.
"""
from __future__ import annotations

from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from flock_torchrl.config.maddpg import MADDPGConfig
from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.modules.set_networks import POOLINGS

# Keys whose value names the option file of a config group (conf/<group>/<value>.yaml): their choices are the files.
GROUP_KEYS = {"algorithm.name": "algorithm", "replay.name": "replay", "logger.backend": "logger", "model.name": "model"}
CHOICES = {
    "policy": ("maddpg", "olfati_saber", "random"),
    "train.best_by": ("bar", "return"),
}
SET_MODELS = ("deepsets", "local")  # networks over sets: one set of weights for every robot, any number of robots
POSITIVE_INTS = ("env.num_envs", "replay.capacity", "train.episodes", "train.eval_every", "train.eval_episodes",
                 "train.checkpoint_every", "eval.episodes", "eval.num_envs")
NON_NEGATIVE_INTS = ("train.keep_checkpoints",)
DEVICE_TYPES = ("cpu", "cuda", "mps")


def _container(node: DictConfig) -> dict[str, Any]:
    return OmegaConf.to_container(node, resolve=True)  # type: ignore[return-value]


def validate_config(cfg: DictConfig) -> DictConfig:
    """Raises ``ValueError`` naming the first key whose value is not allowed; returns ``cfg``.

    Examples:
        >>> validate_config(cfg)  # doctest: +SKIP
        ValueError: config key replay.capacity=100 is smaller than algorithm.batch_size=1024: ...
    """
    for key, allowed in {**group_choices(), **CHOICES}.items():
        value = OmegaConf.select(cfg, key)
        if value not in allowed:
            raise ValueError(f"config key {key}={value!r} is not one of {list(allowed)}")
    for keys, low in ((POSITIVE_INTS, 1), (NON_NEGATIVE_INTS, 0)):
        for key in keys:
            value = OmegaConf.select(cfg, key)
            if value < low:
                raise ValueError(f"config key {key}={value!r} must be >= {low}")
    env = _container(cfg.env)
    env.pop("num_envs", None)  # the batch size, not a simulator field
    FlockingConfig.from_dict(env, prefix="env.")
    MADDPGConfig.from_dict(_container(cfg.algorithm), prefix="algorithm.")
    if cfg.replay.capacity < cfg.algorithm.batch_size:
        raise ValueError(
            f"config key replay.capacity={cfg.replay.capacity} is smaller than algorithm.batch_size="
            f"{cfg.algorithm.batch_size}: no batch could ever be drawn (raise replay.capacity or lower the batch size)"
        )
    check_model(cfg)
    check_device(str(cfg.device))
    return cfg


def group_choices() -> dict[str, tuple[str, ...]]:
    """The allowed values of :data:`GROUP_KEYS`: the option files of each group in the config directory.

    Examples:
        >>> group_choices()["model.name"]
        ('deepsets', 'local', 'mlp')
    """
    from flock_torchrl.hydra_app import config_dir  # hydra_app registers this package's schema: import it late

    root = config_dir()
    return {key: tuple(sorted(path.stem for path in (root / group).glob("*.yaml"))) for key, group in GROUP_KEYS.items()}


def model_name(cfg: DictConfig) -> str:
    """``model.name``; a config without it (a checkpoint older than the key) is ``mlp``.

    Examples:
        >>> model_name(OmegaConf.create({"model": {"actor": {}}}))
        'mlp'
    """
    return OmegaConf.select(cfg, "model.name", default="mlp")


def check_model(cfg: DictConfig) -> None:
    """Raises ``ValueError`` in one line if the model's settings contradict each other or the algorithm's.

    Examples:
        >>> check_model(OmegaConf.create({"model": {"name": "deepsets", "set_encoder": {"pooling": "mean"}},
        ...                                "algorithm": {"parameter_sharing": False}}))
        Traceback (most recent call last):
        ...
        ValueError: model=deepsets shares one actor and one critic over all robots, but algorithm.parameter_sharing=false: drop the override
    """
    name = model_name(cfg)
    encoder = OmegaConf.select(cfg, "model.set_encoder")
    _check_local_model(cfg, name)
    if name not in SET_MODELS:
        if encoder is not None:
            raise ValueError(f"config key model.set_encoder is read by model={'|'.join(SET_MODELS)} only, "
                             f"not model={name}: drop it")
        return
    if encoder is None:
        raise ValueError(f"model={name} needs model.set_encoder (depth, num_cells, pooling)")
    if encoder.pooling not in POOLINGS:
        raise ValueError(f"config key model.set_encoder.pooling={encoder.pooling!r} is not one of {list(POOLINGS)}")
    if not OmegaConf.select(cfg, "algorithm.parameter_sharing", default=True):
        raise ValueError(f"model={name} shares one actor and one critic over all robots, but "
                         "algorithm.parameter_sharing=false: drop the override")


def _check_local_model(cfg: DictConfig, name: str) -> None:
    """model=local needs the env's local observation and ``model.critic_neighbours``; no other model reads either
    (the pooled critic of model=deepsets reads every robot's block of the full layout)."""
    observed = OmegaConf.select(cfg, "env.observed_neighbours")
    critic_neighbours = OmegaConf.select(cfg, "model.critic_neighbours")
    if name == "local":
        if observed is None:
            raise ValueError("model=local reads the local observation: set env.observed_neighbours (e.g. 6)")
        if critic_neighbours is None or critic_neighbours < 1:
            raise ValueError(f"config key model.critic_neighbours={critic_neighbours!r} must be an int >= 1 for "
                             "model=local")
        return
    if critic_neighbours is not None:
        raise ValueError(f"config key model.critic_neighbours is read by model=local only, not model={name}: drop it")
    if name == "deepsets" and observed is not None:
        raise ValueError(f"model=deepsets's pooled critic reads every robot, but env.observed_neighbours={observed}: "
                         "use model=local, or drop the override")


def check_device(device: str) -> None:
    """Raises ``ValueError`` if ``device`` is not a torch device type we support or is not present on this machine."""
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"config key device={device!r} is not a torch device (e.g. cpu, cuda, cuda:1)") from None
    if parsed.type not in DEVICE_TYPES:
        raise ValueError(f"config key device={device!r} is not one of the device types {list(DEVICE_TYPES)}")
    if parsed.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(
                f"config key device={device!r}, but torch finds no CUDA GPU on this machine: use device=cpu"
            )
        if parsed.index is not None and parsed.index >= count:
            raise ValueError(
                f"config key device={device!r}, but this machine has {count} CUDA GPU(s) (cuda:0 to cuda:{count - 1})"
            )
    if parsed.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"config key device={device!r}, but torch finds no MPS device on this machine: use device=cpu")
