"""MADDPG / PER-MADDPG objectives as TorchRL loss modules."""

from flock_torchrl.objectives.maddpg import MADDPGLoss
from flock_torchrl.objectives.optimizers import MADDPGOptimizers
from flock_torchrl.objectives.target_updates import ForeachSoftUpdate

__all__ = ["ForeachSoftUpdate", "MADDPGLoss", "MADDPGOptimizers"]
