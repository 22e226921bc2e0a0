"""``flock-train``: PER-MADDPG / MADDPG training, composed by Hydra.

A run owns its directory: while it writes there it holds an exclusive lock on ``D/.lock`` (``fcntl.flock``,
released when the process ends, by SIGKILL too), and a second ``flock-train`` into ``D`` stops at once naming
the holder's pid. ``resume=D`` continues ``D`` from ``D/checkpoints/last.pt`` exactly (see
:class:`~flock_torchrl.trainers.maddpg_trainer.MADDPGTrainer`); it may only lengthen the run and change its
logging, evaluation and checkpoint cadence (:data:`RESUMABLE_KEYS`, :data:`RESUMABLE_GROUPS`): any other
override is refused in one line naming it.

Examples::

    flock-train                                   # PER-MADDPG, paper config, static scenario
    flock-train experiment=smoke hydra.run.dir=/tmp/run
    flock-train -m algorithm=maddpg,per_maddpg env=free,static,dynamic seed=0,1,2
    flock-train resume=/tmp/run                   # continue from /tmp/run/checkpoints/last.pt
    flock-train resume=/tmp/run train.episodes=120000 logger=csv
"""
from __future__ import annotations

import fcntl
import logging
import os
import signal
import sys
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any, NoReturn

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, OverrideType
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict
from tqdm.auto import tqdm

from flock_torchrl.config import validate_config
from flock_torchrl.files import WriteFailedError
from flock_torchrl.hydra_app import CONFIG_PATH, _run_dir, explicit_run_dir, setup
from flock_torchrl.checkpoint import CheckpointError, load_checkpoint
from flock_torchrl.trainers.maddpg_trainer import TrainingInterrupted
from flock_torchrl.trainers.stop import StopRequest

logger = logging.getLogger("flock_torchrl.train")

# What a resumed run may change: its length, its logging, its evaluation and checkpoint cadence. Everything else
# (env, algorithm, replay, model, seed, device, threads) is fixed by the checkpoint it continues.
RESUMABLE_KEYS = (
    "train.episodes", "train.progress", "train.eval_every", "train.figure_every",
    "train.checkpoint_every", "train.keep_checkpoints", "train.save_buffer", "train.resume_without_buffer",
    "train.final_buffer",
)
RESUMABLE_GROUPS = ("logger",)  # the group choice and every key under it
LOCK_NAME = ".lock"
# What a run leaves in its directory from its very start (Hydra writes .hydra/ before the job runs): a directory
# holding any of these holds a run, which a fresh run must not write over.
RUN_MARKERS = (".hydra", "checkpoints", "tensorboard", "csv", "train.log")

_held: dict[Path, int] = {}  # run directory -> file descriptor holding its lock, for the life of the process


class RunDirInUseError(RuntimeError):
    """Another live process holds the run directory's lock."""


class RunDirHoldsRunError(RuntimeError):
    """A fresh run was pointed at a directory that already holds a run."""


def existing_run(run_dir: str | Path) -> Path | None:
    """The first of :data:`RUN_MARKERS` found in ``run_dir``, or ``None`` when it holds no run.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     before = existing_run(d)
        ...     (Path(d) / "checkpoints").mkdir()
        ...     before, existing_run(d).name
        (None, 'checkpoints')
    """
    path = Path(run_dir)
    return next((path / name for name in RUN_MARKERS if (path / name).exists()), None)


def refuse_existing_run(run_dir: str | Path) -> None:
    """Raises :class:`RunDirHoldsRunError` when ``run_dir`` holds a run, naming ``resume=`` and how to start over."""
    found = existing_run(run_dir)
    if found is not None:
        d = str(run_dir)
        raise RunDirHoldsRunError(
            f"run directory {d!r} already holds a run ({str(found)!r} exists) and a fresh run would write over it: "
            f"continue it with `flock-train resume={d}`, or start over on purpose by removing it first "
            f"(`rm -r {d}`) or by choosing another hydra.run.dir")


# --------------------------------------------------------------------------- the run directory's lock
def hold_run_dir(run_dir: str | Path) -> Path:
    """Takes the exclusive lock of ``run_dir`` (creating it) for this process; a no-op when already held.

    Raises:
        RunDirInUseError: another process holds it (the message names its pid).
        OSError: the directory or its lock file cannot be created (read-only, not a directory).

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     (hold_run_dir(d) / ".lock").read_text().strip() == str(os.getpid())
        ...     release_run_dir(d)
        True
    """
    path = Path(run_dir).resolve()
    if path in _held:
        return path
    path.mkdir(parents=True, exist_ok=True)
    fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise RunDirInUseError(f"run directory {str(path)!r} is in use by process {holder} (it holds "
                               f"{str(path / LOCK_NAME)!r}); wait for it to finish or stop it") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _held[path] = fd
    return path


def release_run_dir(run_dir: str | Path) -> None:
    """Releases :func:`hold_run_dir`'s lock (the process's end releases it too)."""
    fd = _held.pop(Path(run_dir).resolve(), None)
    if fd is not None:
        os.close(fd)


def _fail(message: str) -> NoReturn:
    if logging.getLogger().handlers:  # Hydra's job logging (train.log); before it is set up, stderr only
        logger.error("%s", message)
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _claim(run_dir: str | Path, fresh: bool) -> None:
    """:func:`hold_run_dir` for the command line: one line and exit status 2 instead of a traceback. A ``fresh``
    run is refused a directory that holds a run (checked once, before Hydra writes ``.hydra/`` into it)."""
    try:
        if fresh and Path(run_dir).resolve() not in _held:
            refuse_existing_run(run_dir)
        hold_run_dir(run_dir)
    except (RunDirInUseError, RunDirHoldsRunError) as error:
        _fail(str(error))
    except OSError as error:
        reason = "it is a file, not a directory" if Path(run_dir).is_file() else (error.strerror or error)
        _fail(f"cannot write run directory {str(run_dir)!r}: {reason}")


def _claimed_run_dir(resume: str | None, default: str) -> str:
    """The ``run_dir`` resolver of flock-train: locks the directory before Hydra writes anything into it."""
    run_dir = _run_dir(resume, default)
    _claim(run_dir, fresh=not resume)
    return run_dir


def _claim_explicit_run_dir(argv: Sequence[str]) -> None:
    """Locks a literal ``hydra.run.dir=D`` of a single run before Hydra writes ``D/.hydra`` (the resolver that
    locks the default directory is not called then)."""
    run_dir, overrides = explicit_run_dir(argv)
    if run_dir is not None:
        resuming = any(o.key_or_group == "resume" and o.value() not in (None, "") for o in overrides)
        _claim(run_dir, fresh=not resuming)


# --------------------------------------------------------------------------- resume
def resumed_config(cfg: DictConfig, overrides: Sequence[str], groups: Collection[str]) -> tuple[DictConfig, dict]:
    """The config of the run in ``cfg.resume`` and its last checkpoint, with the overrides resume honours.

    Args:
        cfg: this command's composed config (its overrides applied).
        overrides: this command's override strings (``resume=...`` and ``hydra.*`` are skipped).
        groups: the config group names (Hydra's ``runtime.choices`` keys), to tell ``experiment=quick`` from a key.

    Raises:
        ValueError: an override that resume cannot honour (one line naming it), or fewer ``train.episodes`` than
            the run has done.
        CheckpointError: ``last.pt`` is missing, corrupt or foreign.

    Examples:
        >>> # resumed_config(cfg, ["resume=D", "train.episodes=120"], HydraConfig.get().runtime.choices)
    """
    run_dir = Path(cfg.resume)
    payload = load_checkpoint(run_dir / "checkpoints" / "last.pt", map_location="cpu")
    saved_values = OmegaConf.create(payload["config"])
    parsed = _parse(overrides)
    refused = [reason for reason in (_refusal(o, cfg, saved_values, groups, _saved_choices(run_dir))
                                     for o in parsed) if reason]
    if refused:
        fixed = "it is" if len(refused) == 1 else "they are"
        raise ValueError(f"resume cannot change {', '.join(refused)}: {fixed} fixed by the run's checkpoint; "
                         "start a new run instead")
    # Today's schema and defaults first, so that keys added since the run started get their defaults.
    resumed = cfg.copy()
    resumed.merge_with(saved_values)
    resumed.replay.sampler = saved_values.replay.sampler  # a different sampler's arguments must not mix in
    for key in [o.key_or_group for o in parsed if _resumable(o.key_or_group)]:  # the rest are no-ops
        OmegaConf.update(resumed, key.replace("/", "."), OmegaConf.select(cfg, key.replace("/", ".")), merge=False)
    resumed.resume = str(cfg.resume)
    done = int(payload["counters"]["episodes"])
    if resumed.train.episodes < done:
        raise ValueError(f"resume cannot lower train.episodes to {resumed.train.episodes}: the run has already "
                         f"done {done} episodes")
    # a finished run that is not extended needs no buffer (train.final_buffer=false drops it)
    if payload.get("replay") is None and resumed.train.episodes > done and not resumed.train.resume_without_buffer:
        raise ValueError(
            f"{str(run_dir / 'checkpoints' / 'last.pt')!r} holds no replay buffer (the run used "
            "train.save_buffer=false or finished with train.final_buffer=false), so a resume would not continue the "
            "run exactly: add train.resume_without_buffer=true to go on from an empty buffer (weights, optimizers, "
            "counters, env and random state are restored; updates wait until the buffer holds "
            "algorithm.batch_size transitions)")
    return resumed, payload


def _parse(overrides: Sequence[str]) -> list[Override]:
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    return [o for o in parsed if o.key_or_group != "resume" and not o.key_or_group.startswith(("hydra.", "hydra/"))]


def _refusal(override: Override, cfg: DictConfig, saved: DictConfig, groups: Collection[str],
             saved_choices: dict[str, str]) -> str | None:
    """Why resume cannot honour ``override`` (``'name (old -> new)'``), or ``None`` when it can."""
    key = override.key_or_group
    if _resumable(key):
        return None
    if override.type == OverrideType.DEL:
        return f"{key} (deleting it)"
    if key in groups:
        new, old = str(override.value()), saved_choices.get(key)
        return None if new == old else f"{key} ({old or 'unknown'} -> {new})"
    new, old = _plain(OmegaConf.select(cfg, key)), _plain(OmegaConf.select(saved, key))
    return None if new == old else f"{key} ({old} -> {new})"


def _resumable(key: str) -> bool:
    return key in RESUMABLE_KEYS or key.replace("/", ".").split(".")[0] in RESUMABLE_GROUPS


def _plain(value: Any) -> Any:
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def _saved_choices(run_dir: Path) -> dict[str, str]:
    """The group choices the run was composed with (Hydra's ``.hydra/hydra.yaml``), empty when unknown."""
    path = run_dir / ".hydra" / "hydra.yaml"
    if not path.is_file():
        return {}
    choices = OmegaConf.select(OmegaConf.load(path), "hydra.runtime.choices", default=None)
    return {} if choices is None else {str(k): str(v) for k, v in OmegaConf.to_container(choices).items()}


# --------------------------------------------------------------------------- the job
def _sweep_continuation(cfg: DictConfig, run_dir: Path) -> DictConfig:
    """A sweep launched again continues its runs: a job whose directory holds ``last.pt`` resumes from it."""
    if cfg.resume or not (run_dir / "checkpoints" / "last.pt").is_file():
        return cfg
    cfg = cfg.copy()
    with open_dict(cfg):
        cfg.resume = str(run_dir)
    return cfg


def run(cfg: DictConfig) -> dict[str, float]:
    """Trains (or resumes) one run in Hydra's output directory; returns the final evaluation's metrics.

    A fresh single run refuses a directory that holds a run. In a sweep (``-m``), a job whose directory holds a
    run continues it from ``last.pt`` (bit-exact, as ``resume=`` is), a finished one is left as it is, and one
    killed before its first checkpoint starts again with its stale scalars purged.
    """
    from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer

    if cfg.checkpoint:  # flock-eval's key: a user who means "start from these weights" must not be ignored
        raise ValueError(f"flock-train takes no checkpoint= (got {cfg.checkpoint!r}): it is flock-eval's key; "
                         "continue a run with resume=RUN_DIR")
    hydra_cfg = HydraConfig.get()
    output_dir = Path(hydra_cfg.runtime.output_dir)
    sweep = hydra_cfg.mode == RunMode.MULTIRUN
    if sweep:
        cfg = _sweep_continuation(cfg, output_dir)
    elif not cfg.resume and any((output_dir / name).exists() for name in ("checkpoints", "tensorboard", "csv")):
        refuse_existing_run(output_dir)
    payload = None
    if cfg.resume:
        cfg, payload = resumed_config(cfg, hydra_cfg.overrides.task, hydra_cfg.runtime.choices)
        if sweep and payload["counters"]["episodes"] >= cfg.train.episodes:
            tqdm.write(f"{cfg.resume}: finished ({payload['counters']['episodes']} episodes), left as it is",
                       file=sys.stderr)
            return dict(payload["loop"]["last_eval"])
    validate_config(cfg)
    run_dir = Path(cfg.resume) if cfg.resume else output_dir
    hold_run_dir(run_dir)
    try:
        metrics = _train(MADDPGTrainer(cfg, run_dir, resume=payload, purge_logs=sweep and payload is None), cfg)
    finally:
        release_run_dir(run_dir)
    logger.info("final evaluation: %s", metrics)
    return metrics


def _train(trainer: Any, cfg: DictConfig) -> dict[str, float]:
    if trainer.resumed:
        logger.info("resumed %s at episode %d", trainer.run_dir, trainer.counters.episodes)
        if trainer.buffer is not None and len(trainer.buffer) == 0 and trainer.counters.transitions:
            logger.warning("resumed without the replay buffer (train.resume_without_buffer=true): it starts empty")
    progress = tqdm(total=cfg.train.episodes, initial=trainer.counters.episodes, unit="ep",
                    desc=f"{cfg.algorithm.name}/{cfg.env.scenario}", disable=not cfg.train.progress,
                    dynamic_ncols=True, mininterval=1.0)
    with progress, StopRequest() as stop:
        try:
            metrics = trainer.train(progress, stop=stop)
        finally:
            trainer.logger.close()
    return metrics


def _interrupted(error: TrainingInterrupted, run_dir: Path) -> NoReturn:
    message = f"{error}; continue with `flock-train resume={run_dir}`"
    logger.warning("%s", message)
    print(message, file=sys.stderr)
    raise SystemExit(128 + int(getattr(signal, error.signal_name)))


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def _main(cfg: DictConfig) -> float:
    try:
        metrics = run(cfg)
    except TrainingInterrupted as error:
        _interrupted(error, error.checkpoint.parent.parent)
    except (CheckpointError, RunDirInUseError, RunDirHoldsRunError, WriteFailedError, ValueError) as error:
        _fail(str(error))
    except OSError as error:
        _fail(f"cannot write {str(error.filename)!r}: {error.strerror or error}")
    return float(metrics.get("episode_return", 0.0))


def main() -> None:
    try:
        setup()
        OmegaConf.register_new_resolver("run_dir", _claimed_run_dir, replace=True)
        _claim_explicit_run_dir(sys.argv[1:])
        _main()
    except KeyboardInterrupt:  # before training started, or a second Ctrl-C while the stop checkpoint was written
        print("stopped: interrupted; the last checkpoint written, if any, is intact (resume=RUN_DIR continues it)",
              file=sys.stderr)
        raise SystemExit(128 + signal.SIGINT) from None


if __name__ == "__main__":
    main()
