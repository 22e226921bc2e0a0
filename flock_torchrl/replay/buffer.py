"""A one-call constructor for the centralized rank-based replay buffer (paper §IV.A.2)."""
from __future__ import annotations

from typing import Any

import torch
from tensordict import NestedKey
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer

from flock_torchrl.replay.rank_sampler import RankBasedSampler

__all__ = ["make_rank_based_buffer"]


def make_rank_based_buffer(
    capacity: int,
    *,
    batch_size: int | None = None,
    priority_key: NestedKey = "td_error",
    memmap: bool = False,
    scratch_dir: str | None = None,
    storage_device: torch.device | str | None = None,
    generator: torch.Generator | None = None,
    **sampler_kwargs: Any,
) -> TensorDictReplayBuffer:
    """Builds ``TensorDictReplayBuffer(storage, sampler=RankBasedSampler(capacity, ...))``.

    Args:
        capacity (int): the number of transitions the buffer holds.

    Keyword Args:
        batch_size (int, optional): the default ``rb.sample()`` batch size.
        priority_key (NestedKey, optional): where ``rb.update_tensordict_priority`` reads
            ``|δ|``. Defaults to ``"td_error"``.
        memmap (bool, optional): store on disk with :class:`~torchrl.data.LazyMemmapStorage`
            instead of in memory with :class:`~torchrl.data.LazyTensorStorage`. Defaults to
            ``False``.
        scratch_dir (str, optional): the memmap directory (``memmap=True`` only).
        storage_device (torch.device or str, optional): device of an in-memory storage;
            defaults to the device of the first data written.
        generator (torch.Generator, optional): a dedicated RNG for sampling.
        **sampler_kwargs: forwarded to :class:`RankBasedSampler` (``alpha``, ``beta``, ``eps``,
            ``reduction``, ``normalize_by``, ``rerank_every``, ``exact``, ...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = make_rank_based_buffer(1000, batch_size=32, alpha=0.7, beta=0.5)
        >>> _ = rb.extend(TensorDict({"obs": torch.randn(64, 3)}, [64]))
        >>> rb.sample()["priority_weight"].shape
        torch.Size([32])
    """
    if memmap:
        storage = LazyMemmapStorage(capacity, scratch_dir=scratch_dir)
    else:
        storage = LazyTensorStorage(capacity, device=storage_device or "auto")
    return TensorDictReplayBuffer(
        storage=storage,
        sampler=RankBasedSampler(capacity, **sampler_kwargs),
        priority_key=priority_key,
        batch_size=batch_size,
        generator=generator,
    )
