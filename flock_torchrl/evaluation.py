"""Evaluating policies on fresh episodes: the library under ``flock-eval``, ``flock-export``, ``flock-report`` and
the diagnostics in :mod:`flock_torchrl.analysis`.

* :func:`resolve_checkpoint` turns a path or ``pretrained:<scenario>_<algorithm>`` into a checkpoint file;
  :func:`load_policy` builds a checkpoint's deterministic actor, refusing an env whose observations it cannot
  read (:func:`layout_difference`; a set model, ``model=deepsets``, reads any number of robots and obstacles).
* :func:`baseline_policy` builds the Olfati-Saber controller or the random policy for an env.
* :func:`evaluate` flies a policy on fresh episodes and averages :func:`~flock_torchrl.metrics.episode_metrics`.
* :func:`evaluate_checkpoint` and :func:`evaluate_baseline_for` fly a checkpoint and a baseline on the same
  episodes of the env the checkpoint was trained in, so that their metrics compare.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.config.validate import SET_MODELS, model_name
from flock_torchrl.envs import FlockingConfig, FlockingEnv
from flock_torchrl.metrics import episode_metrics
from flock_torchrl.build import flocking_config, make_env, make_loss
from flock_torchrl.checkpoint import CheckpointError, load_checkpoint

__all__ = [
    "PRETRAINED_PREFIX",
    "BASELINES",
    "resolve_checkpoint",
    "layout_difference",
    "load_policy",
    "baseline_policy",
    "evaluate",
    "evaluate_checkpoint",
    "evaluate_baseline_for",
]

PRETRAINED_PREFIX = "pretrained:"
BASELINES = ("olfati_saber", "random")


def resolve_checkpoint(name: str) -> Path:
    """A path, or ``pretrained:<scenario>_<algorithm>`` for a policy shipped inside the package.

    Raises :class:`CheckpointError` naming the shipped policies when ``<scenario>_<algorithm>`` is not one.

    Examples:
        >>> resolve_checkpoint("runs/x/checkpoints/last.pt")
        PosixPath('runs/x/checkpoints/last.pt')
        >>> resolve_checkpoint("pretrained:static_per_maddpg").name
        'static_per_maddpg.pt'
    """
    if not name.startswith(PRETRAINED_PREFIX):
        return Path(name)
    key = name[len(PRETRAINED_PREFIX):]
    path = Path(str(resources.files("flock_torchrl.pretrained") / f"{key}.pt"))
    if not path.is_file():
        available = sorted(p.stem for p in path.parent.glob("*.pt"))
        raise CheckpointError(f"no shipped policy {key!r}; available: {available}")
    return path


def layout_difference(trained: FlockingConfig, actual: FlockingConfig, where: str = "this env", *,
                      set_model: bool = False) -> str | None:
    """Why a policy trained in ``trained`` cannot read ``actual``'s observations, or ``None`` when it can.

    The observation holds a block per other robot and per obstacle, in ``obstacle_order``: the numbers of robots
    and of obstacles (``n_obstacles`` or the scenario's default) fix its size, and the order its layout (one
    obstacle or none: the same layout either way). ``where`` names ``actual`` in the message. A ``set_model``
    (``model=deepsets``) reads the blocks as sets: it needs only their format, the same in every env of this
    version, so any numbers of robots and obstacles and any order fit it. The other robots' layout
    (``observed_neighbours``: every robot, or the K nearest) must be the one trained with, for every model.

    Examples:
        >>> message = layout_difference(FlockingConfig(scenario="free"), FlockingConfig(scenario="static"), "env=static")
        >>> message.split(": ")[0]
        'was trained with 0 obstacles; env=static has 5'
        >>> layout_difference(FlockingConfig(scenario="free"), FlockingConfig(scenario="static", n_obstacles=0)) is None
        True
        >>> layout_difference(FlockingConfig(n_robots=6), FlockingConfig(n_robots=10), set_model=True) is None
        True
    """
    if trained.observed_neighbours != actual.observed_neighbours:
        return (f"was trained with observed_neighbours={trained.observed_neighbours}; {where} has "
                f"observed_neighbours={actual.observed_neighbours}: the observation layouts differ (override "
                f"env.observed_neighbours={'null' if trained.observed_neighbours is None else trained.observed_neighbours})")
    if set_model:
        return None
    if trained.n_robots != actual.n_robots:
        return (f"was trained with {trained.n_robots} robots; {where} has {actual.n_robots}: the observation sizes "
                f"differ (override env.n_robots={trained.n_robots})")
    count = trained.num_obstacles
    if count != actual.num_obstacles:
        with_them = f"with {count} obstacles" if count else "without obstacles"
        return (f"was trained with {count} obstacles; {where} has {actual.num_obstacles}: the observation sizes "
                f"differ (override env.n_obstacles={count} to fly it in the {actual.scenario} scenario {with_them})")
    if trained.obstacle_order != actual.obstacle_order and count > 1:
        return (f"was trained with obstacle_order={trained.obstacle_order!r}; {where} has obstacle_order="
                f"{actual.obstacle_order!r}: the observation layouts differ (override "
                f"env.obstacle_order={trained.obstacle_order})")
    return None


def load_policy(
    payload: dict[str, Any], env: FlockingEnv, *, name: str = "checkpoint", where: str = "this env"
) -> TensorDictModuleBase:
    """The deterministic actor of a training checkpoint, checked against ``env``'s observation layout.

    ``payload`` is what :func:`~flock_torchrl.checkpoint.load_checkpoint` returns (migrated to today's format).
    Raises :class:`CheckpointError` naming the difference (see :func:`layout_difference`); ``name`` and ``where``
    name the checkpoint and the env in that message.

    Examples:
        >>> payload = load_checkpoint(resolve_checkpoint("pretrained:free_per_maddpg"))
        >>> env = make_env(OmegaConf.create(payload["config"]["env"]), num_envs=1, seed=0, device="cpu")
        >>> policy = load_policy(payload, env)
        >>> policy(env.reset())["agents", "action"].shape == (1, env.config.n_robots, 2)
        True
    """
    train_cfg = OmegaConf.create(payload["config"])
    set_model = model_name(train_cfg) in SET_MODELS
    difference = layout_difference(flocking_config(train_cfg.env), env.config, where, set_model=set_model)
    if difference is not None:
        raise CheckpointError(f"{name} {difference}")
    try:
        loss = make_loss(train_cfg, env)
        loss.load_state_dict(payload["loss"])
    except (RuntimeError, KeyError) as error:
        raise CheckpointError(f"{name} does not fit {where} ({env.config.scenario!r}): {error}") from None
    return loss.actor_network


def baseline_policy(name: str, env: FlockingEnv, seed: int) -> TensorDictModuleBase:
    """The baseline ``name`` for ``env``: ``"olfati_saber"`` (the controller) or ``"random"`` (uniform actions
    drawn from a generator seeded with ``seed``).

    Examples:
        >>> env = make_env(OmegaConf.create({"scenario": "free"}), num_envs=2, seed=0, device="cpu")
        >>> type(baseline_policy("olfati_saber", env, seed=0)).__name__
        'OlfatiSaberController'
        >>> baseline_policy("greedy", env, seed=0)
        Traceback (most recent call last):
        ...
        ValueError: baseline policy must be one of ('olfati_saber', 'random'), got 'greedy'
    """
    from flock_torchrl.policies import OlfatiSaberController, RandomPolicy

    if name not in BASELINES:
        raise ValueError(f"baseline policy must be one of {BASELINES}, got {name!r}")
    if name == "olfati_saber":
        return OlfatiSaberController(env.config)
    spec = env.full_action_spec["agents", "action"]
    return RandomPolicy(spec, generator=torch.Generator(device=env.device).manual_seed(seed))


def evaluate(
    policy: TensorDictModuleBase, env_cfg: DictConfig, eval_cfg: DictConfig, device: str
) -> tuple[dict[str, float], TensorDictBase, FlockingEnv]:
    """Flies ``policy`` deterministically on ``eval_cfg.episodes`` fresh episodes of ``env_cfg``, in batches of
    ``eval_cfg.num_envs`` (batch ``k`` has env seed ``eval_cfg.seed + k``).

    Returns the per-episode metrics averaged over all episodes (plus ``"episodes"``), the first batch's rollout
    and the last batch's env.

    Examples:
        >>> env_cfg = OmegaConf.create({"scenario": "free"})
        >>> eval_cfg = OmegaConf.create({"episodes": 3, "num_envs": 2, "seed": 0})
        >>> probe = make_env(env_cfg, num_envs=1, seed=0, device="cpu")
        >>> metrics, rollout, env = evaluate(baseline_policy("olfati_saber", probe, 0), env_cfg, eval_cfg, "cpu")
        >>> metrics["episodes"], rollout.batch_size[0], env.num_envs
        (3, 2, 1)
    """
    per_episode: dict[str, list[torch.Tensor]] = {}
    first = None
    remaining, batch_index = eval_cfg.episodes, 0
    env = None
    while remaining > 0:
        size = min(eval_cfg.num_envs, remaining)
        env = make_env(env_cfg, num_envs=size, seed=eval_cfg.seed + batch_index, device=device)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = env.rollout(env.config.max_steps, policy, break_when_any_done=False)
        for key, value in episode_metrics(rollout, env.config, reduce=False).items():
            per_episode.setdefault(key, []).append(value.float())
        first = rollout if first is None else first
        remaining -= size
        batch_index += 1
    metrics = {key: float(torch.cat(values).mean()) for key, values in per_episode.items() if values[0].ndim == 1}
    metrics["episodes"] = int(eval_cfg.episodes)
    return metrics, first, env


def fly_checkpoint(
    payload: dict[str, Any], env_cfg: DictConfig, eval_cfg: DictConfig, device: str = "cpu", *,
    name: str = "checkpoint", where: str = "this env",
) -> tuple[dict[str, float], TensorDictBase, FlockingEnv]:
    """:func:`evaluate` of a checkpoint's deterministic policy (:func:`load_policy`) on the episodes of ``env_cfg``
    and ``eval_cfg``: the route of ``flock-eval`` and of :func:`evaluate_checkpoint`.

    Examples:
        >>> payload = load_checkpoint(resolve_checkpoint("pretrained:free_per_maddpg"))
        >>> env_cfg = OmegaConf.create(payload["config"]["env"])
        >>> eval_cfg = OmegaConf.create({"episodes": 2, "num_envs": 2, "seed": 0})
        >>> fly_checkpoint(payload, env_cfg, eval_cfg)[0]["episodes"]
        2
    """
    probe = make_env(env_cfg, num_envs=1, seed=eval_cfg.seed, device=device)
    return evaluate(load_policy(payload, probe, name=name, where=where), env_cfg, eval_cfg, device)


def fly_baseline(
    name: str, env_cfg: DictConfig, eval_cfg: DictConfig, device: str = "cpu"
) -> tuple[dict[str, float], TensorDictBase, FlockingEnv]:
    """:func:`evaluate` of the baseline ``name`` (:func:`baseline_policy`, seeded with ``eval_cfg.seed``).

    Examples:
        >>> cfgs = OmegaConf.create({"scenario": "free"}), OmegaConf.create({"episodes": 2, "num_envs": 2, "seed": 0})
        >>> fly_baseline("olfati_saber", *cfgs)[0]["episodes"]
        2
    """
    probe = make_env(env_cfg, num_envs=1, seed=eval_cfg.seed, device=device)
    return evaluate(baseline_policy(name, probe, eval_cfg.seed), env_cfg, eval_cfg, device)


def _checkpoint_episodes(
    path: str | Path, episodes: int, seed: int, device: str, env_overrides: dict[str, Any] | None = None
) -> tuple[dict[str, Any], DictConfig, DictConfig]:
    """The payload of ``path`` and the env / eval configs of ``episodes`` fresh episodes of seed ``seed`` in the
    env it was trained in (with ``env_overrides`` on top)."""
    payload = load_checkpoint(resolve_checkpoint(str(path)), map_location=device)
    env_cfg = OmegaConf.merge(OmegaConf.create(payload["config"]["env"]), env_overrides or {})
    eval_cfg = OmegaConf.create({"episodes": episodes, "num_envs": episodes, "seed": seed})
    return payload, env_cfg, eval_cfg


def evaluate_checkpoint(
    path: str | Path, episodes: int, seed: int, device: str = "cpu", env_overrides: dict[str, Any] | None = None
) -> dict[str, float]:
    """Mean metrics of a checkpoint's deterministic policy on ``episodes`` fresh episodes of env seed ``seed``,
    in the env it was trained in, changed by ``env_overrides`` (e.g. ``{"n_robots": 10}`` for a set policy).

    Examples:
        >>> evaluate_checkpoint("pretrained:free_per_maddpg", episodes=2, seed=0)["episodes"]
        2
    """
    payload, env_cfg, eval_cfg = _checkpoint_episodes(path, episodes, seed, device, env_overrides)
    return fly_checkpoint(payload, env_cfg, eval_cfg, device, name=str(path))[0]


def evaluate_baseline_for(
    path: str | Path, name: str, episodes: int, seed: int, device: str = "cpu",
    env_overrides: dict[str, Any] | None = None,
) -> dict[str, float]:
    """Mean metrics of baseline ``name`` (e.g. ``"olfati_saber"``) on the episodes that
    :func:`evaluate_checkpoint` flies for the same ``path``, ``episodes``, ``seed`` and ``env_overrides``.

    Examples:
        >>> evaluate_baseline_for("pretrained:free_per_maddpg", "olfati_saber", episodes=2, seed=0)["episodes"]
        2
    """
    _, env_cfg, eval_cfg = _checkpoint_episodes(path, episodes, seed, device, env_overrides)
    return fly_baseline(name, env_cfg, eval_cfg, device)[0]
