"""``flock-eval``: evaluate a trained policy or a baseline on fresh episodes; JSON metrics on the last line.

Examples::

    flock-eval checkpoint=RUN/checkpoints/last.pt env=static eval.episodes=200 eval.seed=123
    flock-eval checkpoint=pretrained:static_per_maddpg
    flock-eval policy=olfati_saber env=dynamic
"""
from __future__ import annotations

import json
import logging
import sys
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
from flock_torchrl.envs import FlockingEnv
from flock_torchrl.hydra_app import CONFIG_PATH, setup
from flock_torchrl.metrics import episode_metrics
from flock_torchrl.trainers.builders import flocking_config, make_env, make_loss, set_threads
from flock_torchrl.trainers.checkpoint import CheckpointError, load_checkpoint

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


def load_policy(payload: dict[str, Any], env: FlockingEnv) -> TensorDictModuleBase:
    """The deterministic actor of a training checkpoint, checked against ``env``'s observation size."""
    train_cfg = OmegaConf.create(payload["config"])
    # flocking_config fills keys that older checkpoints lack with FlockingConfig's defaults (index layout)
    trained_order = flocking_config(train_cfg.env).obstacle_order
    if trained_order != env.config.obstacle_order and env.n_obstacles > 1:  # one obstacle or none: same layout
        raise CheckpointError(
            f"checkpoint was trained with obstacle_order={trained_order!r}, but this env has "
            f"obstacle_order={env.config.obstacle_order!r}: the observation layouts differ "
            f"(override env.obstacle_order={trained_order})"
        )
    try:
        loss = make_loss(train_cfg, env)
        loss.load_state_dict(payload["loss"])
    except (RuntimeError, KeyError) as error:
        raise CheckpointError(
            f"checkpoint does not fit this env (n_robots={env.n_robots}, n_obstacles={env.n_obstacles}, "
            f"scenario={env.config.scenario!r}); it was trained with n_robots={train_cfg.env.n_robots}, "
            f"n_obstacles={train_cfg.env.n_obstacles}, scenario={train_cfg.env.scenario!r}: {error}"
        ) from None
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


def evaluate_baseline_for(path: str | Path, name: str, episodes: int, seed: int, device: str = "cpu") -> dict[str, float]:
    """Mean metrics of baseline ``name`` (e.g. ``"olfati_saber"``) on the episodes that
    :func:`evaluate_checkpoint` flies for the same ``path``, ``episodes`` and ``seed``."""
    _, env_cfg, eval_cfg, probe = _checkpoint_episodes(path, episodes, seed, device)
    return evaluate(baseline_policy(name, probe, seed), env_cfg, eval_cfg, device)[0]


def _env_overridden() -> bool:
    return any(o.split("=")[0].lstrip("+~").startswith("env") for o in HydraConfig.get().overrides.task)


def run(cfg: DictConfig) -> dict[str, Any]:
    validate_config(cfg)
    set_threads(cfg.num_threads)
    env_cfg = cfg.env
    policy_name = cfg.policy
    payload = None
    if policy_name == "maddpg":
        if not cfg.checkpoint:
            raise ValueError("policy=maddpg needs checkpoint=PATH or checkpoint=pretrained:<name>")
        payload = load_checkpoint(resolve_checkpoint(cfg.checkpoint), map_location=cfg.device)
        if not _env_overridden():
            env_cfg = OmegaConf.create(payload["config"]["env"])
    probe = make_env(env_cfg, num_envs=1, seed=cfg.eval.seed, device=cfg.device)
    policy = load_policy(payload, probe) if payload is not None else baseline_policy(policy_name, probe, cfg.eval.seed)
    metrics, rollout, env = evaluate(policy, env_cfg, cfg.eval, cfg.device)
    # "policy" is the actor type; a checkpoint's algorithm (maddpg or per_maddpg) is what trained it
    algorithm = payload["config"]["algorithm"]["name"] if payload is not None else None
    metrics.update(policy=policy_name, algorithm=algorithm, scenario=env.config.scenario, checkpoint=cfg.checkpoint,
                   seed=cfg.eval.seed)
    out_dir = Path(cfg.eval.output_dir) if cfg.eval.output_dir else Path(HydraConfig.get().runtime.output_dir)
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
