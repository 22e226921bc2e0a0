"""``flock-eval``: evaluate a trained policy or a baseline on fresh episodes; JSON metrics on the last line.

A checkpoint is evaluated in the env it was trained in (its saved ``env`` config). The command line's env
overrides apply on top of that: ``env=<scenario>`` sets what the scenario's file sets (its ``scenario``) and keeps
the checkpoint's reward unless ``env/reward=<preset>`` is given; ``env/reward=<preset>`` sets that preset;
``env.key=value`` sets that key. An env whose observations the policy cannot read (other numbers of robots or
obstacles, another obstacle order) is refused, naming the difference and the override that fixes it; a
``model=deepsets`` policy reads any numbers of robots and obstacles (``env.n_robots=10`` for one trained with 6).

Examples::

    flock-eval checkpoint=RUN/checkpoints/last.pt eval.episodes=200 eval.seed=123
    flock-eval checkpoint=pretrained:static_per_maddpg
    flock-eval checkpoint=pretrained:free_per_maddpg env=static env.n_obstacles=0
    flock-eval policy=olfati_saber env=dynamic

This module is the command line (config, env overrides, output files); loading policies and flying episodes is
:mod:`flock_torchrl.evaluation`.
"""
from __future__ import annotations

import json
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from flock_torchrl.config import validate_config
from flock_torchrl.config.schema import EnvSchema
from flock_torchrl.envs import FlockingEnv
from flock_torchrl.evaluation import fly_baseline, fly_checkpoint, resolve_checkpoint
from flock_torchrl.files import WriteFailedError, write_figure_atomically, write_path_atomically, write_text_atomically
from flock_torchrl.hydra_app import CONFIG_PATH, ensure_run_dir, explicit_run_dir, setup
from flock_torchrl.build import set_threads
from flock_torchrl.checkpoint import CheckpointError, load_checkpoint


def _override_key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def env_overrides(overrides: Sequence[str]) -> list[str]:
    """The command-line overrides that concern the env: ``env=...``, ``env/reward=...``, ``env.key=...``."""
    return [o for o in overrides if _override_key(o) in ("env", "env/reward") or _override_key(o).startswith("env.")]


def eval_env_config(trained_env: Mapping[str, Any], cfg: DictConfig, overrides: Sequence[str]) -> DictConfig:
    """The env a checkpoint is evaluated in: its training env, with the command line's env overrides on top.

    ``cfg`` is the composed config, where each override has its parsed value; ``overrides`` are the command
    line's overrides (Hydra's ``overrides.task``). ``env=<scenario>`` sets the scenario (what ``conf/env/*.yaml``
    set besides their reward preset) and keeps ``trained_env``'s reward; ``env/reward=<preset>`` sets the
    composed reward; ``env.key=value`` sets that key, after the groups. Keys ``trained_env`` lacks take the
    schema's defaults.

    Examples:
        >>> eval_env_config(payload["config"]["env"], cfg, ["env=static", "env.n_obstacles=0"])  # doctest: +SKIP
    """
    env = OmegaConf.merge(OmegaConf.structured(EnvSchema), OmegaConf.create(dict(trained_env)))
    keys = [_override_key(override) for override in overrides]
    if "env" in keys:
        env.scenario = cfg.env.scenario
    if "env/reward" in keys:
        env.reward = cfg.env.reward
    for key in (key for key in keys if key.startswith("env.")):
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
        reason = "it is a file" if out_dir.is_file() else error.strerror
        raise ValueError(
            f"config key eval.output_dir={str(out_dir)!r} is not a writable directory ({reason}): "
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
    if cfg.policy != "maddpg" and cfg.checkpoint:
        raise ValueError(f"policy={cfg.policy} evaluates the {cfg.policy} baseline and takes no checkpoint, but "
                         f"checkpoint={cfg.checkpoint} was given: drop checkpoint= to evaluate the baseline, or drop "
                         f"policy={cfg.policy} to evaluate the checkpoint")
    if cfg.policy == "maddpg" and not cfg.checkpoint:
        raise ValueError("policy=maddpg needs checkpoint=PATH or checkpoint=pretrained:<name>")
    if cfg.policy == "maddpg":
        payload = load_checkpoint(resolve_checkpoint(cfg.checkpoint), map_location=cfg.device)
        where = " ".join(env_overrides(overrides)) or "this env"
        metrics, rollout, env = fly_checkpoint(payload, eval_env_config(payload["config"]["env"], cfg, overrides),
                                               cfg.eval, cfg.device, name=cfg.checkpoint, where=where)
        algorithm = payload["config"]["algorithm"]["name"]  # the policy is the actor type; this is what trained it
    else:
        metrics, rollout, env = fly_baseline(cfg.policy, cfg.env, cfg.eval, cfg.device)
        algorithm = None
    metrics.update(policy=cfg.policy, algorithm=algorithm, scenario=env.config.scenario, checkpoint=cfg.checkpoint,
                   seed=cfg.eval.seed)
    _write_figures(rollout, env, out_dir, cfg.eval.gif)
    write_text_atomically(out_dir / "metrics.json", json.dumps(metrics, indent=2), what="metrics")
    return metrics


def _write_figures(rollout: TensorDictBase, env: FlockingEnv, out_dir: Path, gif: bool) -> None:
    """``trajectory.png`` and, with ``gif``, ``episode.gif``: each written whole or not at all."""
    import matplotlib.pyplot as plt

    from flock_torchrl.plotting import plot_trajectories, save_episode_gif

    figure = plot_trajectories(rollout, env.config, env_index=0)
    try:
        write_figure_atomically(figure, out_dir / "trajectory.png", dpi=100)
    finally:
        plt.close(figure)
    if gif:
        write_path_atomically(out_dir / "episode.gif",
                              lambda tmp: save_episode_gif(rollout, env.config, tmp, env_index=0), what="animation")


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def _main(cfg: DictConfig) -> None:
    try:
        metrics = run(cfg)
    except (CheckpointError, WriteFailedError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    print(json.dumps(metrics))


def main() -> None:
    setup()
    run_dir, _ = explicit_run_dir(sys.argv[1:])
    if run_dir is not None:
        ensure_run_dir(run_dir)
    _main()


if __name__ == "__main__":
    main()
