"""``flock-train``: PER-MADDPG / MADDPG training, composed by Hydra (SPEC §4).

Examples::

    flock-train                                   # PER-MADDPG, paper config, static scenario
    flock-train experiment=smoke hydra.run.dir=/tmp/run
    flock-train -m algorithm=maddpg,per_maddpg env=free,static,dynamic seed=0,1,2
    flock-train resume=/tmp/run                   # continue from /tmp/run/checkpoints/last.pt
"""
from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from flock_torchrl.config import validate_config
from flock_torchrl.hydra_app import CONFIG_PATH, setup
from flock_torchrl.trainers.checkpoint import CheckpointError, load_checkpoint

logger = logging.getLogger("flock_torchrl.train")


def resumed_config(cfg: DictConfig) -> tuple[DictConfig, dict]:
    """The saved run's config (with this command's other overrides applied) and its checkpoint."""
    path = Path(cfg.resume) / "checkpoints" / "last.pt"
    payload = load_checkpoint(path, map_location=cfg.device)
    # Start from today's schema and defaults so that keys added since the run started get their defaults.
    saved_values = OmegaConf.create(payload["config"])
    saved = cfg.copy()
    saved.merge_with(saved_values)
    saved.replay.sampler = saved_values.replay.sampler  # a different sampler's arguments must not mix in
    overrides = [o for o in HydraConfig.get().overrides.task if not o.startswith(("resume=", "hydra."))]
    saved.merge_with(OmegaConf.from_dotlist([o.lstrip("+") for o in overrides if "=" in o and "/" not in o.split("=")[0]]))
    saved.resume = str(cfg.resume)
    return saved, payload


def run(cfg: DictConfig) -> dict[str, float]:
    from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer

    payload = None
    if cfg.resume:
        cfg, payload = resumed_config(cfg)
    validate_config(cfg)
    run_dir = Path(cfg.resume) if cfg.resume else Path(HydraConfig.get().runtime.output_dir)
    trainer = MADDPGTrainer(cfg, run_dir)
    if payload is not None:
        trainer.load_state(payload)
        logger.info("resumed %s at episode %d", run_dir, trainer.counters.episodes)
    progress = tqdm(total=cfg.train.episodes, initial=trainer.counters.episodes, unit="ep",
                    desc=f"{cfg.algorithm.name}/{cfg.env.scenario}", disable=not cfg.train.progress,
                    dynamic_ncols=True, mininterval=1.0)
    with progress:
        metrics = trainer.train(progress)
    trainer.logger.close()
    logger.info("final evaluation: %s", metrics)
    return metrics


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def _main(cfg: DictConfig) -> float:
    try:
        metrics = run(cfg)
    except (CheckpointError, ValueError) as error:
        logger.error("%s", error)
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    return float(metrics.get("episode_return", 0.0))


def main() -> None:
    setup()
    _main()


if __name__ == "__main__":
    main()
