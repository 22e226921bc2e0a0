"""Trained policies outside the trainer: plain-tensor actors, and their ONNX and ``torch.export`` files.

:func:`deployed_actor` cuts a checkpoint down to what a robot runs (observation in, bounded action out, no noise);
:func:`write_policy` writes it as ``.onnx`` (for onnxruntime, no torch needed) or ``.pt2`` (``torch.export``, for
C++ through AOTInductor or libtorch). ``flock-export CHECKPOINT OUT.onnx`` is the command.
"""
from flock_torchrl.deploy.actor import DeployedActor, deployed_actor
from flock_torchrl.deploy.formats import FORMATS, DeployError, format_of, write_policy

__all__ = ["FORMATS", "DeployError", "DeployedActor", "deployed_actor", "format_of", "write_policy"]
