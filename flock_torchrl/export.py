"""``flock-export``: ship a trained policy, a checkpoint cut down to its networks and training config.

Usage::

    flock-export RUN/checkpoints/last.pt flock_torchrl/pretrained/static_per_maddpg.pt \\
        --command "flock-train algorithm=per_maddpg env=static seed=3"
    # several candidates (checkpoints, or run directories: their best.pt, else last.pt; with
    # --every-checkpoint all that they kept): the one with the highest mean return on validation episodes
    # is shipped; with --select bar, the one that meets the most quality-bar criteria there, then the one
    # closest to the criteria it misses, then the one furthest from every threshold, then by return
    flock-export runs/sweep/per_maddpg_static_seed* \\
        flock_torchrl/pretrained/static_per_maddpg.pt --episodes 300 --seed 2024

``python -m flock_torchrl.export`` is the same command. The result loads with
``flock-eval checkpoint=pretrained:static_per_maddpg``. Pick a validation ``--seed`` that differs from the
evaluation seed (``eval.seed``, 123) so that the shipped policy is not chosen on its test set.

Next to the weights goes a readable YAML of the training config. Its header names the episodes trained and, as a
``# command:`` line, the ``flock-train`` command that reproduces the training: ``--command``, else the
``# command:`` line of the YAML next to the chosen checkpoint (re-exporting a shipped policy keeps it), else none.
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

from omegaconf import OmegaConf

from flock_torchrl.trainers.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

logger = logging.getLogger(__name__)
KEPT = ("config", "counters", "loss")
SELECTIONS = ("return", "bar")
COMMAND_PREFIX = "# command: "


def recorded_command(checkpoint: str | Path) -> str | None:
    """The command of the ``# command:`` line in the YAML next to ``checkpoint``, or ``None`` without one.

    Examples:
        >>> from flock_torchrl.evaluation import resolve_checkpoint
        >>> recorded_command(resolve_checkpoint("pretrained:free_per_maddpg"))
        'flock-train algorithm=per_maddpg env=free seed=1 train.episodes=20000'
        >>> recorded_command("runs/nowhere/checkpoints/last.pt") is None
        True
    """
    path = Path(checkpoint).with_suffix(".yaml")
    if not path.is_file():
        return None
    for line in path.read_text().splitlines():
        if line.startswith(COMMAND_PREFIX):
            return line[len(COMMAND_PREFIX):].strip()
    return None


def export_policy(source: str | Path, destination: str | Path, command: str | None = None) -> Path:
    """Writes the networks (actors, critics, targets), counters and config of ``source`` to ``destination``.

    The YAML written next to ``destination`` holds the training config under a header: the episodes trained and
    ``# command: <command>`` (default: :func:`recorded_command` of ``source``; no line when neither has one).

    Examples:
        >>> import tempfile
        >>> from flock_torchrl.evaluation import resolve_checkpoint
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = export_policy(resolve_checkpoint("pretrained:free_per_maddpg"), Path(d) / "free.pt")
        ...     path.with_suffix(".yaml").read_text().splitlines()[1]
        '# command: flock-train algorithm=per_maddpg env=free seed=1 train.episodes=20000'
    """
    command = recorded_command(source) if command is None else command
    if command is not None and "\n" in command:
        raise ValueError(f"the command must be one line, got {command!r}")
    payload = load_checkpoint(source)
    slim = {key: payload[key] for key in KEPT}
    slim.update(optimizers=None, noise=None, beta=None, rng=None, replay=None)
    path = save_checkpoint(slim, destination)
    header = f"# training config of {path.name}; trained for {payload['counters']['episodes']} episodes\n"
    if command is not None:
        header += f"{COMMAND_PREFIX}{command}\n"
    path.with_suffix(".yaml").write_text(header + OmegaConf.to_yaml(OmegaConf.create(payload["config"])))
    return path


def candidate_checkpoints(source: str | Path, every_checkpoint: bool = False) -> list[Path]:
    """A checkpoint path as given, or a run directory's ``checkpoints/best.pt`` (else ``last.pt``).

    With ``every_checkpoint``, a run directory gives every ``*.pt`` under its ``checkpoints/`` instead.
    """
    source = Path(source)
    if not source.is_dir():
        return [source]
    folder = source / "checkpoints"
    if every_checkpoint:
        found = sorted(folder.glob("*.pt"))
        if not found:
            raise FileNotFoundError(f"no checkpoints under {folder}")
        return found
    best = folder / "best.pt"
    return [best if best.is_file() else folder / "last.pt"]


def select_policy(
    candidates: list[Path], episodes: int, seed: int, select: str = "return"
) -> tuple[Path, dict[Path, tuple[int, float, float, float]]]:
    """The best of the checkpoints ``candidates`` on ``episodes`` episodes of env seed ``seed``, and every
    candidate's score.

    A score is ``(criteria met, -shortfall, margin, mean return)``, compared in that order. With
    ``select="return"`` the first three parts are always 0, so the return alone decides. With ``select="bar"``
    they are the criteria of :class:`~flock_torchrl.metrics.QualityBar` that the candidate meets on these
    episodes, against Olfati-Saber on the same episodes; how far it is from those it misses
    (:meth:`QualityBar.shortfall`); and how close it comes to failing one (:meth:`QualityBar.margin`): among
    candidates that meet them all, the one furthest from every threshold. The return only breaks a tie after
    that: candidates trained with different rewards have returns in different units.
    """
    from flock_torchrl.evaluation import evaluate_baseline_for, evaluate_checkpoint
    from flock_torchrl.metrics import QualityBar

    if select not in SELECTIONS:
        raise ValueError(f"select must be one of {SELECTIONS}, got {select!r}")
    references = {}
    scores = {}
    for path in candidates:
        metrics = evaluate_checkpoint(path, episodes, seed)
        met, negative_shortfall, margin = 0, 0.0, 0.0
        if select == "bar":
            env = load_checkpoint(path)["config"]["env"]
            flock = (env["scenario"], env["n_robots"])
            if flock not in references:
                references[flock] = evaluate_baseline_for(path, "olfati_saber", episodes, seed)
            bar = QualityBar.for_flock(env["n_robots"])
            met, negative_shortfall, margin = bar.score(metrics, references[flock], env["scenario"])
        scores[path] = (met, negative_shortfall, margin, metrics["episode_return"])
        logger.info("%s: %d criteria met, shortfall %.3f, margin %.3f, validation return %.2f", path, met,
                    -negative_shortfall, margin, metrics["episode_return"])
    return max(scores, key=scores.get), scores


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sources", type=Path, nargs="+", help="checkpoints or run directories")
    parser.add_argument("destination", type=Path)
    parser.add_argument("--episodes", type=int, default=300, help="validation episodes (several sources only)")
    parser.add_argument("--seed", type=int, default=2024, help="validation env seed (several sources only)")
    parser.add_argument("--every-checkpoint", action="store_true",
                        help="a run directory offers every checkpoint it kept, not only best.pt")
    parser.add_argument("--select", choices=SELECTIONS, default="return",
                        help="return: highest validation return; bar: most quality-bar criteria met on the "
                             "validation episodes, then the smallest shortfall on the others, then the largest "
                             "margin to the thresholds, then the return")
    parser.add_argument("--command", default=None,
                        help="the flock-train command that reproduces the training, for the YAML's '# command:' "
                             "line (default: the one in the YAML next to the chosen checkpoint, if any)")
    args = parser.parse_intermixed_args(argv)  # flags may sit between the sources and the destination
    candidates = [p for source in args.sources for p in candidate_checkpoints(source, args.every_checkpoint)]
    if len(candidates) == 1:
        chosen = candidates[0]
    else:
        chosen, scores = select_policy(candidates, args.episodes, args.seed, args.select)
        for path, (met, negative_shortfall, margin, value) in scores.items():
            criteria = f"{met}/4 {-negative_shortfall:7.3f} {margin:7.3f} " if args.select == "bar" else ""
            print(f"{'*' if path == chosen else ' '} {criteria}{value:9.2f}  {path}")
    try:
        path = export_policy(chosen, args.destination, args.command)
    except (ValueError, CheckpointError) as error:
        parser.error(str(error))
    print(f"wrote {path} from {chosen} ({path.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
