"""The centralized rank-based replay buffer (paper §IV.A.2): a one-call constructor and per-agent sampling."""
from __future__ import annotations

from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer

from flock_torchrl.replay.rank_sampler import RankBasedSampler

__all__ = ["make_rank_based_buffer", "sample_per_agent"]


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
            ``reduction``, ``normalize_by``, ``rerank_every``, ...).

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


def sample_per_agent(rb: TensorDictReplayBuffer, n_agents: int, batch_size: int | None = None) -> TensorDictBase:
    """``n_agents`` batches from a rank-based buffer in one call, as one TensorDict ``[n_agents, K]``.

    Every batch comes from the ranking before this round's priority updates (see
    :meth:`RankBasedSampler.sample_per_agent`); give the round's td-errors back in one call with
    ``rb.update_priority(batch["index"], td_error)`` (``[n_agents, K]``, applied in agent order).

    Args:
        rb (TensorDictReplayBuffer): a buffer with a :class:`RankBasedSampler` and a flat storage.
        n_agents (int): the number of batches N.
        batch_size (int, optional): K; defaults to the buffer's batch size.

    Returns:
        The N batches with ``"index"`` and ``"priority_weight"``, batch size ``[N, K]``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = make_rank_based_buffer(1000, batch_size=32)
        >>> _ = rb.extend(TensorDict({"obs": torch.randn(64, 3)}, [64]))
        >>> batch = sample_per_agent(rb, 3)
        >>> batch.batch_size, batch["priority_weight"].shape
        (torch.Size([3, 32]), torch.Size([3, 32]))
        >>> rb.update_priority(batch["index"], torch.rand(3, 32))
    """
    sampler = rb.sampler
    if not isinstance(sampler, RankBasedSampler):
        raise TypeError(f"sample_per_agent needs a RankBasedSampler, got sampler={type(sampler).__name__}")
    if getattr(rb.storage, "ndim", 1) != 1:
        raise ValueError(f"sample_per_agent needs a flat storage, got storage ndim={rb.storage.ndim}")
    batch_size = rb.batch_size if batch_size is None else batch_size
    if batch_size is None:
        raise ValueError("batch_size=None: pass batch_size or build the buffer with one")
    index, info = sampler.sample_per_agent(rb.storage, batch_size, n_agents)
    data = rb.storage.get(index.reshape(-1))
    transform = getattr(rb, "_transform", None)
    if transform is not None and len(transform):
        data = transform(data)
    data = data.reshape(n_agents, batch_size)
    data.set("index", index)
    data.set("priority_weight", info["priority_weight"])
    return data
