"""``flock-eval``: evaluate a trained policy or a baseline on fresh episodes; JSON metrics on the last line.

A checkpoint is evaluated in the env it was trained in (its saved ``env`` config). The command line's env
overrides apply on top of that: ``env=<scenario>`` sets what the scenario's file sets (its ``scenario``) and keeps
the checkpoint's reward unless ``env/reward=<preset>`` is given; ``env/reward=<preset>`` sets that preset;
``env.key=value`` sets that key. An env whose observations the policy cannot read (other numbers of robots or
obstacles, another obstacle order) is refused, naming the difference and the override that fixes it.

Examples::

    flock-eval checkpoint=RUN/checkpoints/last.pt eval.episodes=200 eval.seed=123
    flock-eval checkpoint=pretrained:static_per_maddpg
    flock-eval checkpoint=pretrained:free_per_maddpg env=static env.n_obstacles=0
    flock-eval policy=olfati_saber env=dynamic
"""
from __future__ import annotations

import json
import logging
import sys
import tempfile
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.config import validate_config
from flock_torchrl.config.schema import EnvSchema
from flock_torchrl.envs import FlockingConfig, FlockingEnv
from flock_torchrl.hydra_app import CONFIG_PATH, setup
from flock_torchrl.metrics import episode_metrics
from flock_torchrl.trainers.builders import flocking_config, make_env, make_loss, set_threads
from flock_torchrl.trainers.checkpoint import CheckpointError, load_checkpoint, migrate

logger = logging.getLogger("flock_torchrl.evaluate")
PRETRAINED_PREFIX = "pretrained:"


def resolve_checkpoint(name: str) -> Path:
    """A path, or ``pretrained:<scenario>_<algorithm>`` for a policy shipped inside the package."""
    if not name.startswith(PRETRAINED_PREFIX):
        return Path(name)
    key = name[len(PRETRAINED_PREFIX):]
    path = Path(str(resources.files("flock_torchrl.pretrained") / f"{key}.pt"))
    if not path.is_file():
        available = sorted(p.stem for p in path.parent.glob("*.pt"))
        raise CheckpointError(f"no shipped policy {key!r}; available: {available}")
    return path


def layout_difference(trained: FlockingConfig, actual: FlockingConfig, where: str = "this env") -> str | None:
    """Why a policy trained in ``trained`` cannot read ``actual``'s observations, or ``None`` when it can.

    The observation holds a block per other robot and per obstacle, in ``obstacle_order``: the numbers of robots
    and of obstacles (``n_obstacles`` or the scenario's default) fix its size, and the order its layout (one
    obstacle or none: the same layout either way). ``where`` names ``actual`` in the message.

    Examples:
        >>> message = layout_difference(FlockingConfig(scenario="free"), FlockingConfig(scenario="static"), "env=static")
        >>> message.split(": ")[0]
        'was trained with 0 obstacles; env=static has 5'
        >>> layout_difference(FlockingConfig(scenario="free"), FlockingConfig(scenario="static", n_obstacles=0)) is None
        True
    """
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

    Raises :class:`CheckpointError` naming the difference (see :func:`layout_difference`); ``name`` and ``where``
    name the checkpoint and the env in that message.
    """
    payload = migrate(payload)  # a payload read without load_checkpoint may still be of format version 1
    train_cfg = OmegaConf.create(payload["config"])
    difference = layout_difference(flocking_config(train_cfg.env), env.config, where)
    if difference is not None:
        raise CheckpointError(f"{name} {difference}")
    try:
        loss = make_loss(train_cfg, env)
        loss.load_state_dict(payload["loss"])
    except (RuntimeError, KeyError) as error:
        raise CheckpointError(f"{name} does not fit {where} ({env.config.scenario!r}): {error}") from None
    return loss.actor_network


def baseline_policy(name: str, env: FlockingEnv, seed: int) -> TensorDictModuleBase:
    from flock_torchrl.policies import OlfatiSaberController, RandomPolicy

    if name == "olfati_saber":
        return OlfatiSaberController(env.config)
    spec = env.full_action_spec["agents", "action"]
    return RandomPolicy(spec, generator=torch.Generator(device=env.device).manual_seed(seed))


def evaluate(policy: TensorDictModuleBase, env_cfg: DictConfig, eval_cfg: DictConfig, device: str):
    """Runs ``eval.episodes`` fresh episodes in batches of ``eval.num_envs``; returns (metrics, first rollout, env)."""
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


def _checkpoint_episodes(path: str | Path, episodes: int, seed: int, device: str):
    """The payload of ``path`` and the env / eval configs of ``episodes`` fresh episodes of seed ``seed`` in the
    env it was trained in, with a one-env probe of that env (to build a policy against its specs)."""
    payload = load_checkpoint(resolve_checkpoint(str(path)), map_location=device)
    env_cfg = OmegaConf.create(payload["config"]["env"])
    eval_cfg = OmegaConf.create({"episodes": episodes, "num_envs": episodes, "seed": seed})
    return payload, env_cfg, eval_cfg, make_env(env_cfg, num_envs=1, seed=seed, device=device)


def evaluate_checkpoint(path: str | Path, episodes: int, seed: int, device: str = "cpu") -> dict[str, float]:
    """Mean metrics of a checkpoint's deterministic policy on ``episodes`` fresh episodes of env seed ``seed``,
    in the env it was trained in."""
    payload, env_cfg, eval_cfg, probe = _checkpoint_episodes(path, episodes, seed, device)
    return evaluate(load_policy(payload, probe), env_cfg, eval_cfg, device)[0]


def evaluate_baseline_for(
    path: str | Path, name: str, episodes: int, seed: int, device: str = "cpu"
) -> dict[str, float]:
    """Mean metrics of baseline ``name`` (e.g. ``"olfati_saber"``) on the episodes that
    :func:`evaluate_checkpoint` flies for the same ``path``, ``episodes`` and ``seed``."""
    _, env_cfg, eval_cfg, probe = _checkpoint_episodes(path, episodes, seed, device)
    return evaluate(baseline_policy(name, probe, seed), env_cfg, eval_cfg, device)[0]


def _override_key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def env_overrides(overrides: Sequence[str]) -> list[str]:
    """The command-line overrides that concern the env: ``env=...``, ``env/reward=...``, ``env.key=...``."""
    return [o for o in overrides if _override_key(o) in ("env", "env/reward") or _override_key(o).startswith("env.")]


def _scenario_file_keys(option: str) -> list[str]:
    """The keys that ``conf/env/<option>.yaml`` sets itself (not its defaults list, not the reward preset)."""
    values = OmegaConf.load(Path(CONFIG_PATH) / "env" / f"{option}.yaml")
    return [key for key in values if key not in ("defaults", "reward")]


def eval_env_config(trained_env: Mapping[str, Any], cfg: DictConfig, overrides: Sequence[str]) -> DictConfig:
    """The env a checkpoint is evaluated in: its training env, with the command line's env overrides on top.

    ``cfg`` is the composed config, where each override has its parsed value; ``overrides`` are the command
    line's overrides (Hydra's ``overrides.task``). ``env=<option>`` sets the keys that the option's file sets
    (its scenario) and keeps ``trained_env``'s reward; ``env/reward=<preset>`` sets the composed reward;
    ``env.key=value`` sets that key, after the groups. Keys ``trained_env`` lacks take the schema's defaults.

    Examples:
        >>> eval_env_config(payload["config"]["env"], cfg, ["env=static", "env.n_obstacles=0"])  # doctest: +SKIP
    """
    env = OmegaConf.merge(OmegaConf.structured(EnvSchema), OmegaConf.create(dict(trained_env)))
    dotted = []
    for override in overrides:
        key = _override_key(override)
        if key == "env":
            for name in _scenario_file_keys(override.split("=", 1)[1]):
                env[name] = cfg.env[name]
        elif key == "env/reward":
            env.reward = cfg.env.reward
        elif key.startswith("env."):
            dotted.append(key)
    for key in dotted:
        OmegaConf.update(env, key[len("env."):], OmegaConf.select(cfg, key), merge=False)
    return env


def writable_output_dir(cfg: DictConfig) -> Path:
    """``eval.output_dir`` (or the Hydra run dir), created and checked writable before anything is evaluated."""
    out_dir = Path(cfg.eval.output_dir) if cfg.eval.output_dir else Path(HydraConfig.get().runtime.output_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as error:
        raise ValueError(
            f"config key eval.output_dir={str(out_dir)!r} is not a writable directory ({error.strerror}): "
            "pick another eval.output_dir"
        ) from None
    return out_dir


def run(cfg: DictConfig, overrides: Sequence[str] | None = None) -> dict[str, Any]:
    """Evaluates ``cfg.checkpoint`` (or the baseline ``cfg.policy``), writes ``metrics.json`` and figures.

    ``overrides`` are the command line's overrides (default: Hydra's ``overrides.task``); see
    :func:`eval_env_config` for how they change a checkpoint's env.
    """
    validate_config(cfg)
    set_threads(cfg.num_threads)
    overrides = list(HydraConfig.get().overrides.task if overrides is None else overrides)
    out_dir = writable_output_dir(cfg)
    env_cfg = cfg.env
    policy_name = cfg.policy
    payload = None
    if policy_name == "maddpg":
        if not cfg.checkpoint:
            raise ValueError("policy=maddpg needs checkpoint=PATH or checkpoint=pretrained:<name>")
        payload = load_checkpoint(resolve_checkpoint(cfg.checkpoint), map_location=cfg.device)
        env_cfg = eval_env_config(payload["config"]["env"], cfg, overrides)
    probe = make_env(env_cfg, num_envs=1, seed=cfg.eval.seed, device=cfg.device)
    if payload is not None:
        where = " ".join(env_overrides(overrides)) or "this env"
        policy = load_policy(payload, probe, name=cfg.checkpoint, where=where)
    else:
        policy = baseline_policy(policy_name, probe, cfg.eval.seed)
    metrics, rollout, env = evaluate(policy, env_cfg, cfg.eval, cfg.device)
    # "policy" is the actor type; a checkpoint's algorithm (maddpg or per_maddpg) is what trained it
    algorithm = payload["config"]["algorithm"]["name"] if payload is not None else None
    metrics.update(policy=policy_name, algorithm=algorithm, scenario=env.config.scenario, checkpoint=cfg.checkpoint,
                   seed=cfg.eval.seed)
    _write_figures(rollout, env, out_dir, cfg.eval.gif)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def _write_figures(rollout, env: FlockingEnv, out_dir: Path, gif: bool) -> None:
    import matplotlib.pyplot as plt

    from flock_torchrl.plotting import plot_trajectories, save_episode_gif

    out_dir.mkdir(parents=True, exist_ok=True)
    figure = plot_trajectories(rollout, env.config, env_index=0)
    figure.savefig(out_dir / "trajectory.png", dpi=100)
    plt.close(figure)
    if gif:
        save_episode_gif(rollout, env.config, out_dir / "episode.gif", env_index=0)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def _main(cfg: DictConfig) -> None:
    try:
        metrics = run(cfg)
    except (CheckpointError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    print(json.dumps(metrics))


def main() -> None:
    setup()
    _main()


if __name__ == "__main__":
    main()
