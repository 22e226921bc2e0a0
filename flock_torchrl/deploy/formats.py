"""Writing a :class:`~flock_torchrl.deploy.DeployedActor` as ONNX (``.onnx``) or a ``torch.export`` program (``.pt2``).

Both files take ``observation`` (float32) and give ``action`` (float32) with a dynamic batch axis; a set policy's
whole-flock file has a dynamic robot axis too (its observation length follows from it, ``obs_dim(N)``), so one
file flies any flock size. The ONNX file is written with torch's ``torch.export``-based exporter (``onnxscript``)
and checked with ``onnx.checker``.
"""
from __future__ import annotations

import contextlib
import io
import logging
from pathlib import Path

import torch

from flock_torchrl.deploy.actor import DeployedActor
from flock_torchrl.files import write_path_atomically

__all__ = ["FORMATS", "DeployError", "format_of", "write_policy"]

logger = logging.getLogger(__name__)
FORMATS = {".onnx": "onnx", ".pt2": "pt2"}
MIN_OPSET = 18  # the oldest opset torch's torch.export-based ONNX exporter writes


class DeployError(Exception):
    """A deployment file that cannot be written as asked (the format, the opset, the policy)."""


def format_of(path: str | Path, given: str | None = None) -> str:
    """``given``, else the format of ``path``'s suffix; a :class:`DeployError` naming both when they disagree."""
    suffix = Path(path).suffix.lower()
    if given is None:
        if suffix not in FORMATS:
            raise DeployError(f"cannot tell the format of {str(path)!r}: name it *.onnx or *.pt2, or pass --format")
        return FORMATS[suffix]
    if given not in FORMATS.values():
        raise DeployError(f"unknown format {given!r}; known: {sorted(FORMATS.values())}")
    return given


def dynamic_shapes(actor: DeployedActor) -> dict:
    """The batch axis, and a set policy's robot axis, as dynamic dimensions of ``torch.export``."""
    batch = torch.export.Dim("batch")
    if actor.robot is None and actor.is_set_policy:
        # the robot axis and the observation length (6 + 4(N-1) + 5M) both free: torch.export finds their relation
        return {"observation": {0: batch, 1: torch.export.Dim.AUTO, 2: torch.export.Dim.AUTO}}
    return {"observation": {0: batch}}


def write_policy(actor: DeployedActor, path: str | Path, fmt: str, opset: int | None = None) -> Path:
    """Writes ``actor`` to ``path`` in format ``fmt`` (``"onnx"`` or ``"pt2"``), atomically; returns the path.

    Examples:
        >>> import tempfile
        >>> from flock_torchrl.checkpoint import load_checkpoint
        >>> from flock_torchrl.evaluation import resolve_checkpoint
        >>> from flock_torchrl.deploy import deployed_actor
        >>> actor = deployed_actor(load_checkpoint(resolve_checkpoint("pretrained:free_maddpg")), robot=0)
        >>> with tempfile.TemporaryDirectory() as d:
        ...     program = torch.export.load(write_policy(actor, Path(d) / "robot0.pt2", "pt2"))
        >>> tuple(program.module()(torch.zeros(5, actor.obs_dim)).shape)
        (5, 2)
    """
    path = Path(path)
    example = actor.example_observation()
    if fmt == "onnx":
        _check_onnx(opset)
    with torch.no_grad():
        program = _export(actor, example)
    if fmt == "pt2":
        return write_path_atomically(path, lambda temporary: torch.export.save(program, temporary))
    return write_path_atomically(path, lambda temporary: _write_onnx(program, temporary, opset))


def _export(actor: DeployedActor, example: torch.Tensor) -> torch.export.ExportedProgram:
    try:
        return torch.export.export(actor, (example,), dynamic_shapes=dynamic_shapes(actor), strict=False)
    except Exception as error:  # torch.export's errors are pages of guards; the first line says which
        raise DeployError(f"torch.export could not trace the actor: {str(error).splitlines()[0]}") from None


def _check_onnx(opset: int | None) -> None:
    try:
        import onnx
        import onnxscript  # noqa: F401  (torch's exporter needs it)
    except ImportError as error:
        raise DeployError(f"writing ONNX needs the deploy extra (pip install 'flock_torchrl[deploy]'): {error}") from None
    newest = onnx.defs.onnx_opset_version()
    if opset is not None and not MIN_OPSET <= opset <= newest:
        raise DeployError(f"--opset {opset} is not one the installed exporter writes ({MIN_OPSET} to {newest})")


def _write_onnx(program: torch.export.ExportedProgram, path: Path, opset: int | None) -> None:
    import onnx
    # the exporter reports its stages on stdout (library code does not print) and warns that torchvision's ops are
    # not registered (the actors use none)
    registration = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registration.level
    registration.setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            onnx_program = torch.onnx.export(program, input_names=["observation"], output_names=["action"],
                                             opset_version=opset, dynamo=True)
    finally:
        registration.setLevel(level)
    onnx_program.save(str(path))
    onnx.checker.check_model(str(path))
