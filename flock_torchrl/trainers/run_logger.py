"""Run monitoring: TorchRL's TensorBoard / CSV loggers plus figures, behind one small interface."""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Mapping

from matplotlib.figure import Figure
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import TensorboardLogger, get_logger

from flock_torchrl.files import write_figure_atomically

logger = logging.getLogger(__name__)
BACKENDS = ("tensorboard", "csv", "none")


class RunLogger:
    """Scalars, hyperparameters and figures of one run.

    ``backend="tensorboard"`` writes event files to ``<run_dir>/tensorboard``; ``"csv"`` writes TorchRL's CSV
    logs to ``<run_dir>/csv``; ``"none"`` logs nothing. Figures are always saved as PNG under
    ``<run_dir>/figures`` and, with TensorBoard, also added to the event file.

    ``resume_step`` is the step (episode) of the checkpoint a resumed run starts from: what an interrupted
    process logged after it is dropped, so that no step is read twice. TensorBoard gets a writer with
    ``purge_step=resume_step + 1`` (readers then hide every earlier event at or after that step); the CSV
    files lose their rows after ``resume_step``.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     run = RunLogger("csv", d)
        ...     run.log_scalars({"train/x": 1.0}, step=20)
        ...     run.log_scalars({"train/x": 2.0}, step=40)
        ...     run.close()
        ...     RunLogger("csv", d, resume_step=20).close()
        ...     (Path(d) / "csv" / "scalars" / "train" / "x.csv").read_text()
        '20,1.0\\n'
    """

    def __init__(self, backend: str, run_dir: str | Path, resume_step: int | None = None) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"logger backend {backend!r} is not one of {list(BACKENDS)}")
        self.backend = backend
        self.run_dir = Path(run_dir)
        self.figure_dir = self.run_dir / "figures"
        self.figure_dir.mkdir(parents=True, exist_ok=True)
        self._logger: Any = None
        purge_step = None if resume_step is None else resume_step + 1
        if purge_step is not None:
            self._drop_logged_after(purge_step, backend)
        if backend == "tensorboard":  # get_logger's TensorBoard writer has no purge_step, which a resume needs
            self._logger = PurgingTensorboardLogger(exp_name="tensorboard", log_dir=str(self.run_dir),
                                                     purge_step=purge_step)
        else:  # "csv", or None for "none"
            self._logger = get_logger("" if backend == "none" else backend, str(self.run_dir), backend)

    def _drop_logged_after(self, purge_step: int, backend: str) -> None:
        """Drops the CSV rows at ``purge_step`` or later; marks TensorBoard's for purging when the run switched
        away from it (a writer of this backend marks them itself)."""
        if (self.run_dir / "csv" / "scalars").is_dir():
            drop_csv_rows_from(self.run_dir / "csv" / "scalars", purge_step)
        if backend != "tensorboard" and (self.run_dir / "tensorboard").is_dir():
            PurgingTensorboardLogger(exp_name="tensorboard", log_dir=str(self.run_dir), purge_step=purge_step).close()

    def log_scalars(self, scalars: Mapping[str, float], step: int) -> None:
        if self._logger is None:
            return
        for name, value in scalars.items():
            self._logger.log_scalar(name, float(value), step=step)

    def log_hparams(self, cfg: DictConfig) -> None:
        if self.backend != "tensorboard":
            return
        flat = _flatten(OmegaConf.to_container(cfg, resolve=True))
        metrics = {"hparam/placeholder": 0.0}
        self._logger.experiment.add_hparams(
            {k: v if isinstance(v, (int, float, str, bool)) else str(v) for k, v in flat.items()}, metrics,
            run_name=".",
        )

    def log_figure(self, name: str, figure: Figure, step: int) -> Path:
        path = write_figure_atomically(figure, self.figure_dir / f"{name.replace('/', '_')}_{step:08d}.png", dpi=100)
        if self.backend == "tensorboard":
            self._logger.experiment.add_figure(name, figure, global_step=step, close=False)
        return path

    def flush(self) -> None:
        """Puts everything logged so far on disk (called before each checkpoint)."""
        if self._logger is not None:
            self._logger.flush()

    def close(self) -> None:
        if self._logger is not None:
            self._logger.close()


class PurgingTensorboardLogger(TensorboardLogger):
    """TorchRL's TensorBoard logger, its ``SummaryWriter`` opened with ``purge_step`` (``None``: purge nothing)."""

    def __init__(self, exp_name: str, log_dir: str, purge_step: int | None = None) -> None:
        self._purge_step = purge_step  # read by _create_experiment, which the parent's __init__ calls
        super().__init__(exp_name=exp_name, log_dir=log_dir)

    def _create_experiment(self) -> Any:
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(log_dir=str(Path(self.log_dir) / self.exp_name), purge_step=self._purge_step)


def drop_csv_rows_from(directory: Path, step: int) -> None:
    """Removes the rows at ``step`` or later from every TorchRL CSV scalar file (``step,value``) under ``directory``.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     _ = (Path(d) / "a.csv").write_text("20,1.0\\n40,2.0\\n")
        ...     drop_csv_rows_from(Path(d), 21)
        ...     (Path(d) / "a.csv").read_text()
        '20,1.0\\n'
    """
    for path in sorted(directory.rglob("*.csv")):
        lines = path.read_text().splitlines(keepends=True)
        kept = [line for line in lines if line.strip() and _csv_step(line) < step and line.endswith("\n")]
        if len(kept) != len(lines):
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_text("".join(kept))
            os.replace(tmp, path)


def _csv_step(line: str) -> float:
    try:
        return float(line.split(",", 1)[0])
    except ValueError:  # a row cut short by a kill mid-write
        return float("inf")


def _flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(tree, dict):
        return {prefix.rstrip("."): tree}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        out.update(_flatten(value, f"{prefix}{key}."))
    return out
