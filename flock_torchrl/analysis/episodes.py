"""Policies on shared episodes, for the diagnostics that compare them: the policies named ``LABEL=CHECKPOINT`` on
their command lines, each on fresh episodes of the env it was trained in, then the Olfati-Saber controller on the
same episodes."""
from __future__ import annotations

import argparse
from collections.abc import Iterator

from omegaconf import OmegaConf
from tensordict.nn import TensorDictModuleBase

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.evaluation import baseline_policy, load_policy, resolve_checkpoint
from flock_torchrl.build import make_env
from flock_torchrl.checkpoint import load_checkpoint

__all__ = ["split_label", "split_labels", "policies_on_episodes"]


def split_label(item: str) -> tuple[str, str]:
    """``"LABEL=CHECKPOINT"`` -> ``(label, checkpoint)``; a ``ValueError`` names an item without ``=``.

    Examples:
        >>> split_label("shipped=pretrained:static_per_maddpg")
        ('shipped', 'pretrained:static_per_maddpg')
    """
    label, sep, checkpoint = item.partition("=")
    if not sep:
        raise ValueError(f"expected LABEL=CHECKPOINT, got {item!r}")
    return label, checkpoint


def split_labels(parser: argparse.ArgumentParser, items: list[str]) -> list[tuple[str, str]]:
    """Every ``"LABEL=CHECKPOINT"`` of a command line split; a malformed one ends the command via ``parser.error``."""
    try:
        return [split_label(item) for item in items]
    except ValueError as error:
        parser.error(str(error))


def policies_on_episodes(
    labelled: list[tuple[str, str]], episodes: int, seed: int
) -> Iterator[tuple[str, TensorDictModuleBase, FlockingEnv]]:
    """``(label, policy, env)`` for each ``(label, checkpoint)``, with ``episodes`` envs of seed ``seed``, and
    last ``("Olfati-Saber", controller, env)`` on the last checkpoint's env, reseeded to the same episodes.

    Examples:
        >>> [label for label, _, _ in policies_on_episodes([("shipped", "pretrained:free_per_maddpg")], 2, 0)]
        ['shipped', 'Olfati-Saber']
    """
    if not labelled:
        raise ValueError("policies_on_episodes needs at least one (label, checkpoint), got none")
    env = None
    for label, checkpoint in labelled:
        payload = load_checkpoint(resolve_checkpoint(checkpoint))
        env = make_env(OmegaConf.create(payload["config"]["env"]), num_envs=episodes, seed=seed, device="cpu")
        yield label, load_policy(payload, env), env
    env.set_seed(seed)
    yield "Olfati-Saber", baseline_policy("olfati_saber", env, seed), env
