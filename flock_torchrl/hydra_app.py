"""Hydra plumbing shared by the entry points: the schema, the resolvers, the config path."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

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
    import sys

    if not resume:
        return default
    if not Path(str(resume)).is_dir():
        print(f"error: resume directory {str(resume)!r} does not exist (or is not a directory)", file=sys.stderr)
        raise SystemExit(2)
    return str(resume)


def _hydra_subdir(resume: str | None) -> str:
    """Keep the original run's ``.hydra/`` intact when resuming into it."""
    return ".hydra_resume" if resume else ".hydra"


def setup() -> None:
    """Registers the schema and the resolvers (idempotent); call before ``hydra.main`` runs."""
    register_configs()
    OmegaConf.register_new_resolver("run_dir", _run_dir, replace=True)
    OmegaConf.register_new_resolver("hydra_subdir", _hydra_subdir, replace=True)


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
