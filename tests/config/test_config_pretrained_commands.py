"""Each shipped policy's YAML records the flock-train command that reproduces its training; the command composes
to the YAML's config.

What is compared: everything that changes the training updates (seed, env with its reward, algorithm, model,
replay, train.episodes, which sets the noise, beta and learning-rate schedules). What is ignored, and why:

- train.eval_every, eval_episodes, eval_seed, checkpoint_every, keep_checkpoints, save_buffer,
  resume_without_buffer, save_best, best_by, figure_every, progress: which checkpoints are written and which one is best.pt, not the updates (the in-training
  evaluation has its own env generator);
- eval.*, logger, device, num_threads, resume, checkpoint, policy: flock-eval's settings and logistics;
- env.obstacle_order when the scenario has at most one obstacle: the observation is the same either way.

The YAML predates some keys: those whose default changed are filled by the checkpoint migration (version 1 ran
with the index order), the others by today's defaults, as when the checkpoint is loaded.
"""
from pathlib import Path

import pytest
import torch
import yaml
from omegaconf import OmegaConf

from flock_torchrl.config.schema import Config
from flock_torchrl.envs import FlockingConfig
from flock_torchrl.checkpoint import migrate

PRETRAINED = Path(__file__).resolve().parents[2] / "flock_torchrl" / "pretrained"
NAMES = sorted(p.stem for p in PRETRAINED.glob("*.pt"))
SIX_ROBOTS = ["free_per_maddpg_n6", "static_per_maddpg_n6"]  # shared set policies trained with six robots
PREFIX = "# command: flock-train "
IGNORED = {"eval", "logger", "device", "num_threads", "resume", "checkpoint", "policy"}
IGNORED_TRAIN = {"eval_every", "eval_episodes", "eval_seed", "checkpoint_every", "keep_checkpoints", "save_buffer",
                 "resume_without_buffer", "final_buffer", "save_best", "best_by", "figure_every", "progress"}


def comparable(config: dict) -> dict:
    values = OmegaConf.to_container(OmegaConf.merge(OmegaConf.structured(Config), config), resolve=True)
    values = {key: value for key, value in values.items() if key not in IGNORED}
    values["train"] = {key: value for key, value in values["train"].items() if key not in IGNORED_TRAIN}
    if FlockingConfig(scenario=values["env"]["scenario"], n_obstacles=values["env"]["n_obstacles"]).num_obstacles <= 1:
        values["env"].pop("obstacle_order")
    return values


def recorded_command(name: str) -> list[str]:
    lines = [line for line in (PRETRAINED / f"{name}.yaml").read_text().splitlines() if line.startswith(PREFIX)]
    assert len(lines) == 1, f"{name}.yaml records no (or several) '{PREFIX}...' lines"
    return lines[0][len(PREFIX):].split()


def test_every_shipped_policy_is_covered():
    three = [f"{s}_{a}" for s in ("dynamic", "free", "static") for a in ("maddpg", "per_maddpg")]
    assert NAMES == sorted(three + SIX_ROBOTS)


@pytest.mark.parametrize("name", NAMES)
def test_recorded_command_composes_to_the_shipped_config(compose_config, name):
    saved = migrate({"version": 1, "config": yaml.safe_load((PRETRAINED / f"{name}.yaml").read_text())})["config"]
    composed = OmegaConf.to_container(compose_config(*recorded_command(name)), resolve=True)
    assert comparable(composed) == comparable(saved)


@pytest.mark.parametrize("name", NAMES)
def test_the_yaml_is_the_checkpoint_config(name):
    payload = torch.load(PRETRAINED / f"{name}.pt", weights_only=True)
    assert payload["config"] == yaml.safe_load((PRETRAINED / f"{name}.yaml").read_text())
