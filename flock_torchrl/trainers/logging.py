"""Run monitoring: TorchRL's TensorBoard / CSV loggers plus figures, behind one small interface."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping

from matplotlib.figure import Figure
from omegaconf import DictConfig, OmegaConf

logger = logging.getLogger(__name__)


class RunLogger:
    """Scalars, hyperparameters and figures of one run.

    ``backend="tensorboard"`` writes event files to ``<run_dir>/tensorboard``; ``"csv"`` writes TorchRL's CSV
    logs to ``<run_dir>/csv``; ``"none"`` logs nothing. Figures are always saved as PNG under
    ``<run_dir>/figures`` and, with TensorBoard, also added to the event file.
    """

    def __init__(self, backend: str, run_dir: str | Path) -> None:
        self.backend = backend
        self.run_dir = Path(run_dir)
        self.figure_dir = self.run_dir / "figures"
        self.figure_dir.mkdir(parents=True, exist_ok=True)
        self._logger: Any = None
        if backend == "tensorboard":
            from torchrl.record.loggers import TensorboardLogger

            self._logger = TensorboardLogger(exp_name="tensorboard", log_dir=str(self.run_dir))
        elif backend == "csv":
            from torchrl.record.loggers import CSVLogger

            self._logger = CSVLogger(exp_name="csv", log_dir=str(self.run_dir))
        elif backend != "none":
            raise ValueError(f"logger backend {backend!r} is not one of ['tensorboard', 'csv', 'none']")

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
        path = self.figure_dir / f"{name.replace('/', '_')}_{step:08d}.png"
        figure.savefig(path, dpi=100)
        if self.backend == "tensorboard":
            self._logger.experiment.add_figure(name, figure, global_step=step, close=False)
        return path

    def flush(self) -> None:
        if self.backend == "tensorboard":
            self._logger.experiment.flush()

    def close(self) -> None:
        if self.backend == "tensorboard":
            self._logger.experiment.close()


def _flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(tree, dict):
        return {prefix.rstrip("."): tree}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        out.update(_flatten(value, f"{prefix}{key}."))
    return out
