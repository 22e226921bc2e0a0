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

What it refuses (one line on stderr, exit status 2, nothing written):

* a destination that is one of the sources, a ``pretrained:<name>`` (give the file's path), an existing training checkpoint (one that holds the optimizer, noise,
  RNG or replay state a resume needs), any file in a run directory's ``checkpoints/`` folder (it belongs to
  ``flock-train``), an existing file that is not a flock_torchrl policy, a directory, a name not ending in ``.pt``,
  or a ``.pt`` whose ``.yaml`` neighbour exists and is not the training config of an exported policy. Overwriting
  an earlier exported (slim) policy and its YAML is allowed: that is how a policy is re-shipped.
* a source path that does not exist, or a ``pretrained:`` name that is not shipped (a typo: nothing is validated
  until it is fixed); ``--episodes`` below 1, a negative ``--seed``, a ``--command`` that is empty or of several
  lines.

Among several candidates, a directory that is not a run (no ``checkpoints/best.pt`` or ``last.pt``; with
``--every-checkpoint``, no ``checkpoints/*.pt``) and a checkpoint that cannot be read or evaluated (corrupt,
damaged, foreign, incompatible) are skipped with a warning naming them; it is an error only when no candidate is
left. A failed write (full disk, read-only directory) names the path and, for a full disk, the space needed; the
temporary file is removed and an earlier policy and its YAML are left as they were.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import os
from pathlib import Path

from omegaconf import OmegaConf

from flock_torchrl.files import WriteFailedError, write_text_atomically
from flock_torchrl.cli import fail, non_negative_int, one_line, positive_int, show_warnings
from flock_torchrl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

logger = logging.getLogger(__name__)
KEPT = ("config", "counters", "loss")
# What a training checkpoint holds beyond a policy: state a resume needs, which an exported policy sets to None.
TRAINING_STATE = ("optimizers", "noise", "beta", "rng", "replay", "loop")
SELECTIONS = ("return", "bar")
COMMAND_PREFIX = "# command: "
HEADER_PREFIX = "# training config of "
DEPLOY_SUFFIXES = (".onnx", ".pt2")  # the formats of flock_torchrl.deploy; not imported from it, to keep --help quick
BASELINE_POLICIES = ("olfati_saber", "random")  # flock-eval's policies without a checkpoint
PRETRAINED_PREFIX = "pretrained:"  # as flock_torchrl.evaluation's; not imported from it, to keep --help quick
RUN_MARKERS = (".hydra", "tensorboard", "train.log")  # what flock-train puts next to a run's checkpoints/


class ExportRefusedError(ValueError):
    """``flock-export`` refuses its arguments (a destination it must not write, no usable source); one line."""


def recorded_command(checkpoint: str | Path) -> str | None:
    """The command of the ``# command:`` line in the YAML next to ``checkpoint``, or ``None`` without one.

    An unreadable YAML, or an empty command line, counts as none: the command is a comment, not the policy.

    Examples:
        >>> from flock_torchrl.evaluation import resolve_checkpoint
        >>> recorded_command(resolve_checkpoint("pretrained:free_per_maddpg"))
        'flock-train experiment=paper algorithm=per_maddpg env=free seed=1 train.episodes=20000 algorithm.update_mode=sequential'
        >>> recorded_command("runs/nowhere/checkpoints/last.pt") is None
        True
    """
    path = Path(checkpoint).with_suffix(".yaml")
    try:
        lines = path.read_text().splitlines() if path.is_file() else []
    except (OSError, UnicodeDecodeError):
        lines = []
    for line in lines:
        if line.startswith(COMMAND_PREFIX):
            return line[len(COMMAND_PREFIX):].strip() or None
    return None


def one_line_command(command: str) -> str:
    """``command`` if it fits on the YAML's ``# command:`` line (one line, not empty); else :class:`ValueError`.

    Examples:
        >>> one_line_command("flock-train env=free seed=7")
        'flock-train env=free seed=7'
        >>> one_line_command("flock-train\\nseed=1")
        Traceback (most recent call last):
        ...
        ValueError: the command must be one line, got 'flock-train\\nseed=1'
    """
    if "\n" in command or "\r" in command:
        raise ValueError(f"the command must be one line, got {command!r}")
    if not command.strip():
        raise ValueError(f"the command must not be empty, got {command!r} (leave --command out for no command line)")
    return command


def _one_line_command_argument(text: str) -> str:
    try:
        return one_line_command(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _in_run_checkpoints_folder(path: Path) -> bool:
    """Whether ``path`` lies in the ``checkpoints/`` folder of a ``flock-train`` run directory."""
    folder = path.absolute().parent
    return folder.name == "checkpoints" and any((folder.parent / marker).exists() for marker in RUN_MARKERS)


def _same_file(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        with contextlib.suppress(OSError):
            return os.path.samefile(a, b)  # also a hard link or another spelling of the path
    return a.absolute().resolve() == b.absolute().resolve()


def check_destination(destination: str | Path, sources: list[Path]) -> Path:
    """``destination`` as a :class:`~pathlib.Path` if :func:`export_policy` may write it (and its ``.yaml``).

    Raises:
        ExportRefusedError: naming the path and why (see the module docstring): nothing may be written over a
            source, a training checkpoint, a run's ``checkpoints/`` folder or a file that is not an exported
            policy; the name must end in ``.pt`` and lie below directories, not files.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     check_destination(Path(d) / "policy.pt", []).name
        'policy.pt'
        >>> check_destination("policy.yaml", [])
        Traceback (most recent call last):
        ...
        flock_torchrl.export.ExportRefusedError: destination 'policy.yaml' must end in .pt (its training config is written next to it as .yaml)
    """
    if str(destination).startswith(PRETRAINED_PREFIX):  # a name flock-eval reads, not a path this can write
        name = str(destination)[len(PRETRAINED_PREFIX):].removesuffix(".pt")
        raise ExportRefusedError(f"destination {str(destination)!r} is a shipped policy's name, not a file; give its "
                                 f"path, e.g. {f'flock_torchrl/pretrained/{name}.pt'!r}")
    destination = Path(destination)
    where = f"destination {str(destination)!r}"
    if destination.is_dir():
        raise ExportRefusedError(f"{where} is a directory; give the file to write, e.g. "
                                 f"{str(destination / 'policy.pt')!r}")
    if destination.suffix != ".pt":
        raise ExportRefusedError(f"{where} must end in .pt (its training config is written next to it as .yaml)")
    for source in sources:
        if _same_file(destination, source):
            raise ExportRefusedError(f"{where} is the source {str(source)!r}; export to another file")
    if _in_run_checkpoints_folder(destination):
        raise ExportRefusedError(f"{where} is in the checkpoints/ folder of a run, which belongs to flock-train "
                                 "(its best.pt / last.pt resume the run); export somewhere else")
    for ancestor in destination.absolute().parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise ExportRefusedError(f"{where} is below {str(ancestor)!r}, which is a file, not a directory")
            break
    if destination.exists():
        try:
            earlier = load_checkpoint(destination)
        except CheckpointError as error:
            raise ExportRefusedError(f"{where} exists and is not a readable flock_torchrl policy ({error}); remove "
                                     "it first if it is to be replaced") from None
        if any(earlier.get(key) is not None for key in TRAINING_STATE):
            raise ExportRefusedError(f"{where} is a training checkpoint (it holds the optimizer and replay state a "
                                     "resume needs); export to another file")
    config = destination.with_suffix(".yaml")
    if config.exists():
        try:
            with config.open(encoding="utf-8") as handle:
                first = handle.readline()
        except (OSError, UnicodeDecodeError):
            first = ""
        if not first.startswith(HEADER_PREFIX):
            raise ExportRefusedError(f"{where}: {str(config)!r} exists and is not the training config of an exported "
                                     "policy, and flock-export writes its YAML there; remove it or export elsewhere")
    return destination


def export_policy(source: str | Path, destination: str | Path, command: str | None = None) -> Path:
    """Writes the networks (actors, critics, targets), counters and config of ``source`` to ``destination``.

    The YAML written next to ``destination`` holds the training config under a header: the episodes trained and
    ``# command: <command>`` (default: :func:`recorded_command` of ``source``; no line when neither has one).
    Both files are written whole or not at all: if the YAML cannot be written, an earlier ``destination`` is put
    back (it was kept as a hard link, which needs no disk space). Call :func:`check_destination` first: this
    function writes wherever it is told.

    Raises:
        CheckpointError: ``source`` is missing, corrupt, damaged or no policy, or ``destination`` cannot be
            written (the message names it and, for a full disk, the space needed).
        WriteFailedError: the YAML cannot be written.
        ValueError: ``command`` is not one line.

    Examples:
        >>> import tempfile
        >>> from flock_torchrl.evaluation import resolve_checkpoint
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = export_policy(resolve_checkpoint("pretrained:free_per_maddpg"), Path(d) / "free.pt")
        ...     path.with_suffix(".yaml").read_text().splitlines()[1]
        '# command: flock-train experiment=paper algorithm=per_maddpg env=free seed=1 train.episodes=20000 algorithm.update_mode=sequential'
    """
    destination = Path(destination)
    command = recorded_command(source) if command is None else one_line_command(command)
    payload = load_checkpoint(source)
    missing = [key for key in KEPT if key not in payload]
    if missing:
        raise CheckpointError(f"checkpoint {str(source)!r} is not a policy checkpoint (it lacks {missing})")
    slim = {key: payload[key] for key in KEPT}
    slim.update(optimizers=None, noise=None, beta=None, rng=None, replay=None)
    header = f"{HEADER_PREFIX}{destination.name}; trained for {payload['counters']['episodes']} episodes\n"
    if command is not None:
        header += f"{COMMAND_PREFIX}{command}\n"
    text = header + OmegaConf.to_yaml(OmegaConf.create(payload["config"]))
    earlier = _keep_earlier(destination)
    try:
        path = save_checkpoint(slim, destination)
        write_text_atomically(path.with_suffix(".yaml"), text, what="training config")
    except (CheckpointError, WriteFailedError):
        _put_back(destination, earlier)
        raise
    finally:
        if earlier is not None:
            with contextlib.suppress(OSError):
                earlier.unlink(missing_ok=True)
    return path


def _keep_earlier(path: Path) -> Path | None:
    """A hard link to the file at ``path`` (``None`` without one, or where links are not supported)."""
    if not path.is_file():
        return None
    kept = path.with_name(f".{path.name}.earlier")
    try:
        kept.unlink(missing_ok=True)  # left by an export that was killed
        os.link(path, kept)
    except OSError:
        return None
    return kept


def _put_back(path: Path, earlier: Path | None) -> None:
    """Undoes the weights of a half-done export: the earlier file back at ``path``, or no file when there was none."""
    with contextlib.suppress(OSError):
        if earlier is not None:
            os.replace(earlier, path)
        elif path.exists():
            path.unlink()


def candidate_checkpoints(source: str | Path, every_checkpoint: bool = False) -> list[Path]:
    """A checkpoint path as given (or a shipped ``pretrained:<name>``), or a run directory's
    ``checkpoints/best.pt`` (else ``last.pt``).

    With ``every_checkpoint``, a run directory gives every ``*.pt`` under its ``checkpoints/`` instead.

    Raises:
        FileNotFoundError: ``source`` does not exist, or is no shipped policy.
        NotADirectoryError: ``source`` is a directory but not a run (no checkpoint where one should be).

    Examples:
        >>> candidate_checkpoints("pretrained:free_maddpg")[0].name
        'free_maddpg.pt'
        >>> candidate_checkpoints("runs/nowhere")
        Traceback (most recent call last):
        ...
        FileNotFoundError: source 'runs/nowhere' does not exist
    """
    if str(source).startswith(PRETRAINED_PREFIX):
        from flock_torchrl.evaluation import resolve_checkpoint

        try:
            return [resolve_checkpoint(str(source))]
        except CheckpointError as error:
            raise FileNotFoundError(f"source {str(source)!r}: {error}") from None
    source = Path(source)
    if not source.exists():
        raise FileNotFoundError(f"source {str(source)!r} does not exist")
    if not source.is_dir():
        return [source]
    folder = source / "checkpoints"
    if every_checkpoint:
        # Hidden names are temporary files of a write in progress, not checkpoints.
        found = sorted(p for p in folder.glob("*.pt") if p.is_file() and not p.name.startswith("."))
        if not found:
            raise NotADirectoryError(f"{str(source)!r} is not a run directory with checkpoints (no "
                                     f"{str(folder / '*.pt')!r})")
        return found
    for name in ("best.pt", "last.pt"):
        if (folder / name).is_file():
            return [folder / name]
    raise NotADirectoryError(f"{str(source)!r} is not a run directory with checkpoints (no "
                             f"{str(folder / 'best.pt')!r} or last.pt)")


def gather_candidates(sources: list[str | Path], every_checkpoint: bool = False) -> list[Path]:
    """Every source's :func:`candidate_checkpoints`, each file once; a directory without checkpoints is skipped
    with a warning naming it.

    Raises:
        FileNotFoundError: a source does not exist (a typo: better told before a long validation).
        ExportRefusedError: no source gives a candidate; the message names each and why.

    Examples:
        >>> [p.name for p in gather_candidates(["pretrained:free_maddpg", "pretrained:free_maddpg"])]
        ['free_maddpg.pt']
    """
    candidates: list[Path] = []
    skipped: list[str] = []
    for source in sources:
        try:
            found = candidate_checkpoints(source, every_checkpoint)
        except NotADirectoryError as error:
            skipped.append(str(error))
            continue
        candidates += [path for path in found if not any(_same_file(path, known) for known in candidates)]
    if not candidates:
        raise ExportRefusedError("; ".join(skipped) if len(skipped) == 1 else
                                 "no source gives a checkpoint: " + "; ".join(skipped))
    for reason in skipped:
        logger.warning("skipped: %s", reason)
    return candidates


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

    A candidate that cannot be read or evaluated (corrupt, damaged, foreign, not fitting its own env) is skipped
    with a warning naming it, and has no score.

    Raises:
        ValueError: ``episodes`` is below 1 or ``select`` is not one of :data:`SELECTIONS`.
        ExportRefusedError: no candidate could be evaluated; the message names each and why.
    """
    from flock_torchrl.evaluation import evaluate_baseline_for, evaluate_checkpoint
    from flock_torchrl.metrics import QualityBar

    if select not in SELECTIONS:
        raise ValueError(f"select must be one of {SELECTIONS}, got {select!r}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    references = {}
    scores = {}
    failures = []
    for path in candidates:
        try:
            metrics = evaluate_checkpoint(path, episodes, seed)
            env = load_checkpoint(path)["config"]["env"] if select == "bar" else None
        except CheckpointError as error:
            logger.warning("skipped %s: %s", path, one_line(error))
            failures.append(f"{path}: {one_line(error)}")
            continue
        met, negative_shortfall, margin = 0, 0.0, 0.0
        if env is not None:
            flock = (env["scenario"], env["n_robots"])
            if flock not in references:
                references[flock] = evaluate_baseline_for(path, "olfati_saber", episodes, seed)
            bar = QualityBar.for_flock(env["n_robots"])
            met, negative_shortfall, margin = bar.score(metrics, references[flock], env["scenario"])
        scores[path] = (met, negative_shortfall, margin, metrics["episode_return"])
        logger.info("%s: %d criteria met, shortfall %.3f, margin %.3f, validation return %.2f", path, met,
                    -negative_shortfall, margin, metrics["episode_return"])
    if not scores:
        raise ExportRefusedError(f"none of the {len(candidates)} candidates could be evaluated: " + "; ".join(failures))
    return max(scores, key=scores.get), scores


def main(argv: list[str] | None = None) -> None:
    """``flock-export``: see the module docstring.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     main(["pretrained:free_maddpg", str(Path(d) / "free.pt")])  # doctest: +ELLIPSIS
        wrote .../free.pt from .../free_maddpg.pt (... KiB)
    """
    parser = argparse.ArgumentParser(
        prog="flock-export", description=__doc__.split("\n")[0],
        epilog="The destination may replace an earlier exported policy (re-shipping it), never a source, a "
               "training checkpoint, a file in a run's checkpoints/ folder or a file that is not a flock_torchrl "
               "policy. Among several candidates, directories without checkpoints and unreadable checkpoints are "
               "skipped with a warning.")
    parser.add_argument("sources", nargs="+",
                        help="checkpoints, run directories or pretrained:<name> (shipped policies)")
    parser.add_argument("destination", type=Path,
                        help="the .pt to write (its config goes next to it as .yaml); not a training checkpoint")
    parser.add_argument("--episodes", type=positive_int, default=300,
                        help="validation episodes, >= 1 (several sources only)")
    parser.add_argument("--seed", type=non_negative_int, default=2024,
                        help="validation env seed, >= 0 (several sources only)")
    parser.add_argument("--every-checkpoint", action="store_true",
                        help="a run directory offers every checkpoint it kept, not only best.pt")
    parser.add_argument("--select", choices=SELECTIONS, default="return",
                        help="return: highest validation return; bar: most quality-bar criteria met on the "
                             "validation episodes, then the smallest shortfall on the others, then the largest "
                             "margin to the thresholds, then the return")
    parser.add_argument("--command", default=None, type=_one_line_command_argument,
                        help="the flock-train command that reproduces the training, for the YAML's '# command:' "
                             "line (default: the one in the YAML next to the chosen checkpoint, if any)")
    parser.add_argument("--format", choices=("onnx", "pt2"), default=None,
                        help="write the deployable actor (observation -> action) as ONNX or a torch.export program "
                             "instead of a .pt policy (default: from the destination's suffix, .onnx / .pt2)")
    parser.add_argument("--robot", type=non_negative_int, default=None,
                        help="ONNX / .pt2 only: robot I's actor alone, [batch, obs_dim] -> [batch, 2]")
    parser.add_argument("--opset", type=positive_int, default=None, help="ONNX only: the opset to write")
    parser.add_argument("--force", action="store_true", help="ONNX / .pt2 only: replace an existing file")
    args = parser.parse_intermixed_args(argv)  # flags may sit between the sources and the destination
    show_warnings()
    deploy_options = args.format, args.robot, args.opset, args.force or None
    if args.destination.suffix.lower() in DEPLOY_SUFFIXES or any(o is not None for o in deploy_options):
        _deploy(args)
        return
    try:
        candidates = gather_candidates(args.sources, args.every_checkpoint)
        destination = check_destination(args.destination, candidates)
    except (FileNotFoundError, ExportRefusedError) as error:
        fail(str(error))
    if len(candidates) == 1:
        chosen = candidates[0]
    else:
        try:
            chosen, scores = select_policy(candidates, args.episodes, args.seed, args.select)
        except ExportRefusedError as error:
            fail(str(error))
        for path, (met, negative_shortfall, margin, value) in scores.items():
            criteria = f"{met}/4 {-negative_shortfall:7.3f} {margin:7.3f} " if args.select == "bar" else ""
            print(f"{'*' if path == chosen else ' '} {criteria}{value:9.2f}  {path}")
    try:
        path = export_policy(chosen, destination, args.command)
    except (ValueError, CheckpointError, WriteFailedError) as error:
        fail(str(error))
    print(f"wrote {path} from {chosen} ({path.stat().st_size / 1024:.0f} KiB)")


def _deploy(args: argparse.Namespace) -> None:
    """``flock-export SOURCE OUT.onnx|OUT.pt2``: the deployable actor of one checkpoint (``flock_torchrl.deploy``)."""
    from flock_torchrl.deploy import DeployError, deployed_actor, format_of, write_policy

    baselines = [source for source in args.sources if source in BASELINE_POLICIES]
    if baselines:
        fail(f"{baselines[0]!r} is a baseline controller, not a trained checkpoint: it has no network to export")
    if len(args.sources) != 1:
        fail(f"an ONNX / .pt2 export takes one checkpoint, got {len(args.sources)}: {args.sources}")
    destination = args.destination
    if destination.exists() and not args.force:
        fail(f"{destination} exists; pass --force to replace it")
    if destination.is_dir():
        fail(f"{destination} is a directory")
    try:
        fmt = format_of(destination, args.format)
        (source,) = gather_candidates(args.sources)
        actor = deployed_actor(load_checkpoint(source), args.robot)
        path = write_policy(actor, destination, fmt, args.opset)
    except (FileNotFoundError, ExportRefusedError, CheckpointError, DeployError, ValueError, WriteFailedError) as error:
        fail(str(error))
    print(f"wrote {path} ({fmt}, {path.stat().st_size / 1024:.0f} KiB) from {source}")


if __name__ == "__main__":
    main()
