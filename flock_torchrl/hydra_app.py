"""Hydra plumbing shared by the entry points: the schema, the resolvers, the config path."""
from __future__ import annotations

import hashlib
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from omegaconf import DictConfig, OmegaConf

from flock_torchrl.config import register_configs


def config_dir() -> Path:
    """The directory of the Hydra configs: inside the installed package, else the repository's ``conf/``.

    A wheel ships the repository's top-level ``conf/`` as ``flock_torchrl/conf`` (pyproject's package-dir);
    a checkout or an editable install has no such directory and reads ``conf/`` next to the package.

    Returns:
        The absolute directory that holds ``config.yaml``.

    Raises:
        FileNotFoundError: neither location holds ``config.yaml``.

    Examples:
        >>> (config_dir() / "config.yaml").is_file()
        True
    """
    package = Path(str(resources.files("flock_torchrl"))).resolve()
    candidates = (package / "conf", package.parent / "conf")
    for candidate in candidates:
        if (candidate / "config.yaml").is_file():
            return candidate
    raise FileNotFoundError(f"no Hydra config.yaml in {[str(c) for c in candidates]}")


CONFIG_PATH = str(config_dir())


def _run_dir(resume: str | None, default: str) -> str:
    """A resumed run writes into its own directory, which must exist; a new one into ``default``.

    Hydra creates the run directory before the job starts, so a missing ``resume`` directory is refused here,
    in one line and with exit status 2, before anything is created.
    """
    if not resume:
        return default
    if not Path(str(resume)).is_dir():
        print(f"error: resume directory {str(resume)!r} does not exist (or is not a directory)", file=sys.stderr)
        raise SystemExit(2)
    return str(resume)


def explicit_run_dir(argv: Sequence[str]) -> tuple[str | None, list[Override]]:
    """A single run's literal ``hydra.run.dir=D`` on the command line (``None`` without one, in a sweep, or when
    D holds an interpolation), with the parsed overrides; malformed overrides are left for Hydra to report.

    Examples:
        >>> explicit_run_dir(["seed=1", "hydra.run.dir=/tmp/run"])[0]
        '/tmp/run'
    """
    if {"-m", "--multirun"} & set(argv):
        return None, []
    candidates = [arg for arg in argv if "=" in arg and not arg.startswith("-")]
    try:
        overrides = OverridesParser.create().parse_overrides(candidates)
    except Exception:  # noqa: BLE001 - malformed overrides are Hydra's to report
        return None, []
    for override in overrides:
        value = override.value()
        if override.key_or_group == "hydra.run.dir" and isinstance(value, str) and "${" not in value:
            return value, overrides
    return None, overrides


def ensure_run_dir(run_dir: str) -> None:
    """Creates ``run_dir``, or exits with status 2 and one line naming it (a path under a file, a read-only disk)
    before Hydra tries and fails with a traceback."""
    try:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
    except OSError as error:
        reason = "it is a file, not a directory" if Path(run_dir).is_file() else (error.strerror or error)
        print(f"error: cannot create run directory {run_dir!r} (hydra.run.dir): {reason}", file=sys.stderr)
        raise SystemExit(2) from None


def _hydra_subdir(resume: str | None, output_dir: str | None = None) -> str:
    """Keep the original run's ``.hydra/`` intact when resuming into it (``resume=D``, or a sweep launched again
    over directories that hold runs)."""
    if resume or (output_dir and (Path(output_dir) / ".hydra" / "config.yaml").is_file()):
        return ".hydra_resume"
    return ".hydra"


def _sweep_subdir(algorithm: str, scenario: str, seed: int, other_overrides: str = "") -> str:
    """A sweep job's directory, a function of its overrides: ``<algorithm>_<scenario>_seed<seed>``, then, when the
    job has other overrides (Hydra's ``override_dirname`` less the keys ``conf/config.yaml`` excludes), ``_`` and
    the first 8 hex digits of their SHA-1 (short and fixed-length; ``.hydra/overrides.yaml`` has them in full).

    Examples:
        >>> _sweep_subdir("per_maddpg", "static", 3), _sweep_subdir("maddpg", "free", 0, "env/reward=paper")
        ('per_maddpg_static_seed3', 'maddpg_free_seed0_52bd4a6b')
    """
    name = f"{algorithm}_{scenario}_seed{seed}"
    return f"{name}_{hashlib.sha1(other_overrides.encode()).hexdigest()[:8]}" if other_overrides else name


def setup() -> None:
    """Registers the schema and the resolvers (idempotent); call before ``hydra.main`` runs."""
    register_configs()
    OmegaConf.register_new_resolver("run_dir", _run_dir, replace=True)
    OmegaConf.register_new_resolver("hydra_subdir", _hydra_subdir, replace=True)
    OmegaConf.register_new_resolver("sweep_subdir", _sweep_subdir, replace=True)


def compose(overrides: list[str] | tuple[str, ...] = ()) -> DictConfig:
    """The config ``flock-train`` would compose for ``overrides``, built in Python (benchmarks, notebooks, tests).

    The schema and the resolvers are registered first; Hydra's global state is cleared before and after, so the
    call can be repeated and nests inside nothing.

    Examples:
        >>> cfg = compose(["env=free", "seed=3"])
        >>> cfg.env.scenario, cfg.seed
        ('free', 3)
    """
    from hydra import compose as hydra_compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    setup()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
            return hydra_compose(config_name="config", overrides=list(overrides))
    finally:
        GlobalHydra.instance().clear()
