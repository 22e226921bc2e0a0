"""A drop-in ``SoftUpdate`` whose step is one fused ``foreach`` call."""

from __future__ import annotations

import torch
from torchrl.objectives import LossModule, SoftUpdate

__all__ = ["ForeachSoftUpdate"]


class ForeachSoftUpdate(SoftUpdate):
    """:class:`torchrl.objectives.SoftUpdate` with the same update, ``θ' ← θ' + τ (θ − θ')``, in one call.

    ``SoftUpdate.step`` rebuilds detached TensorDict views of every source and target parameter on each call
    (about 0.4 ms for MADDPG's 36 tensors on one CPU thread, vs 0.05 ms for the arithmetic). This subclass
    discovers the same ``target_*_params`` / ``*_params`` pairs (through the parent's ``init_``), keeps flat
    lists of the leaf tensors, and updates them with ``torch._foreach_lerp_`` under ``no_grad``.

    Build it after moving the loss to its device (as with ``SoftUpdate``, whose tensor references it shares).

    Args:
        loss_module: the loss whose targets are updated.

    Keyword Args:
        tau: Polyak factor (``1 - eps``). eps: decay factor, exclusive with ``tau``.

    Examples:
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
        >>> from flock_torchrl.objectives import ForeachSoftUpdate, MADDPGLoss
        >>> loss = MADDPGLoss(make_maddpg_actor(Bounded(-1.0, 1.0, shape=(2, 2)), 4), make_maddpg_critic(2, 4, 2))
        >>> updater = ForeachSoftUpdate(loss, tau=0.01)
        >>> updater.step()
    """

    def __init__(self, loss_module: LossModule, *, eps: float | None = None, tau: float | None = None) -> None:
        super().__init__(loss_module, eps=eps, tau=tau)
        sources, targets = [], []
        for key, source in self._sources.items(True, True):
            key = key if isinstance(key, tuple) else (key,)
            sources.append(source)
            targets.append(self._targets.get(("target_" + key[0], *key[1:])))
        self._source_list = sources
        self._target_list = targets

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError(f"{type(self).__name__} must be initialized (init_()) before step()")
        with torch.no_grad():
            torch._foreach_lerp_(self._target_list, self._source_list, 1.0 - self.eps)
