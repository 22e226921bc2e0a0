"""MADDPG / PER-MADDPG objectives as TorchRL loss modules."""

from flock_torchrl.objectives.batched_update import BatchedMADDPGUpdate, RoundResult
from flock_torchrl.objectives.joint_update import JointResult, JointSharedUpdate
from flock_torchrl.objectives.maddpg import MADDPGLoss
from flock_torchrl.objectives.optimizers import MADDPGOptimizers
from flock_torchrl.objectives.target_updates import ForeachSoftUpdate

__all__ = ["BatchedMADDPGUpdate", "ForeachSoftUpdate", "JointResult", "JointSharedUpdate", "MADDPGLoss",
           "MADDPGOptimizers", "RoundResult"]
