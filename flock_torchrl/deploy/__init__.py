"""Trained policies outside the trainer: plain-tensor actors, their ONNX and ``torch.export`` files, and the
observation a robot builds on board.

:func:`deployed_actor` cuts a checkpoint down to what a robot runs (observation in, bounded action out, no noise);
:func:`write_policy` writes it as ``.onnx`` (for onnxruntime, no torch needed) or ``.pt2`` (``torch.export``, for
C++ through AOTInductor or libtorch). ``flock-export CHECKPOINT OUT.onnx`` is the command.
:func:`~flock_torchrl.deploy.observation.robot_observation` needs NumPy only: importing it (or this package)
does not import torch; the other names import it when first used.
"""
from __future__ import annotations

import importlib
from typing import Any

__all__ = ["FORMATS", "DeployError", "DeployedActor", "deployed_actor", "format_of", "robot_observation",
           "write_policy"]

_HOMES = {"DeployedActor": "actor", "deployed_actor": "actor", "FORMATS": "formats", "DeployError": "formats",
          "format_of": "formats", "write_policy": "formats", "robot_observation": "observation"}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
