"""Ship a trained policy: strip a checkpoint down to its networks and the config they were trained with.

Usage::

    python -m flock_torchrl.trainers.export RUN/checkpoints/last.pt flock_torchrl/pretrained/static_per_maddpg.pt

The result loads with ``flock-eval checkpoint=pretrained:static_per_maddpg``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from omegaconf import OmegaConf

from flock_torchrl.trainers.checkpoint import load_checkpoint, save_checkpoint

KEPT = ("config", "counters", "loss")


def export_policy(source: str | Path, destination: str | Path) -> Path:
    """Writes the networks (actors, critics, targets), counters and config of ``source`` to ``destination``."""
    payload = load_checkpoint(source)
    slim = {key: payload[key] for key in KEPT}
    slim.update(optimizers=None, noise=None, beta=None, rng=None, replay=None)
    path = save_checkpoint(slim, destination)
    # A readable copy of the training config next to the weights.
    header = f"# training config of {path.name}; trained for {payload['counters']['episodes']} episodes\n"
    path.with_suffix(".yaml").write_text(header + OmegaConf.to_yaml(OmegaConf.create(payload["config"])))
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("destination", type=Path)
    args = parser.parse_args(argv)
    path = export_policy(args.source, args.destination)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
