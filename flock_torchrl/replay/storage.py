"""A ``LazyTensorStorage`` whose batched reads use ``index_select``.

TorchRL's ``TensorStorage.get`` gathers a batch with advanced indexing (``tensor[index]`` on every leaf), which
on CPU costs about 3x an ``index_select`` of the same rows (1.67 ms vs 0.57 ms for 1024 joint transitions
out of 1e6, ``benchmarks/train_throughput.py``). Every other behaviour is the parent's.
"""
from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage


class GatherTensorStorage(LazyTensorStorage):
    """:class:`torchrl.data.LazyTensorStorage` with a faster ``get`` for 1-D integer indices.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import TensorDictReplayBuffer
        >>> from flock_torchrl.replay.storage import GatherTensorStorage
        >>> rb = TensorDictReplayBuffer(storage=GatherTensorStorage(100), batch_size=8)
        >>> _ = rb.extend(TensorDict({"obs": torch.arange(10.0)}, [10]))
        >>> rb.storage.get(torch.tensor([3, 1]))["obs"].tolist()
        [3.0, 1.0]
    """

    def get(self, index: Any) -> Any:
        storage = self._storage
        fast = (
            self.initialized
            and isinstance(index, torch.Tensor)
            and index.ndim == 1
            and not index.dtype.is_floating_point
            and index.dtype != torch.bool
            and isinstance(storage, TensorDictBase)
        )
        if not fast:
            return super().get(index)
        size = len(self)
        if index.numel() and (int(index.max()) >= size or int(index.min()) < -size):
            raise IndexError(f"index out of range for a storage holding {size} items")
        index = torch.where(index < 0, index + size, index).to(storage.device)
        return _index_select(storage, index)


def _index_select(data: TensorDictBase, index: torch.Tensor) -> TensorDictBase:
    """``data[index]`` for a 1-D integer index, keeping every nested batch size."""
    out = {}
    for key, value in data.items():
        out[key] = _index_select(value, index) if isinstance(value, TensorDictBase) else value.index_select(0, index)
    return TensorDict(out, batch_size=[index.numel(), *data.batch_size[1:]], device=data.device)
