"""Rank-based prioritized experience replay as a first-class TorchRL ``Sampler``.

Paper §IV.A.2, eq. (8)-(11), after Schaul et al. (2016): transition k is drawn with probability
``P(k) = rank(k)^-α / Σ_j rank(j)^-α`` over the S filled slots (rank 1 = largest |δ|) and its loss
is weighted by ``ω_k = (S·P(k))^-β`` normalized by the largest weight of the batch.
"""
from __future__ import annotations

import logging
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.data.replay_buffers.samplers import PrioritizedSampler, Sampler
from torchrl.data.replay_buffers.storages import Storage

from flock_torchrl.replay import _compiled
from flock_torchrl.replay._compiled import (
    MAX_SLOTS,
    SLOT_MASK,
    RankIndex,
    as_tensor,
    key_priorities,
    key_slots,
    make_keys,
)
from flock_torchrl.replay.power_law import NORMALIZATIONS, PowerLawRanks

__all__ = ["RankBasedSampler"]

logger = logging.getLogger(__name__)

_REDUCTIONS = ("max", "min", "mean", "median", "sum")
_DTYPES = {torch.float32: np.float32, torch.float64: np.float64}
_STATE_FILE = "rank_sampler_state.pt"
_UNRANKED = -1
_SKIPPED_INDEX = -1  # TorchRL's MaxValueWriter marks rows it did not write with index -1
_EMPTY_STORAGE_ERROR = "Cannot sample from an empty storage."


def _as_python_float(value: Any, name: str) -> float:
    """Casts numbers, 0-d tensors and numpy scalars (what LinearScheduler writes) to float."""
    if isinstance(value, torch.Tensor):
        if value.numel() != 1:
            raise ValueError(f"{name} must be a scalar, got {name}={value}")
        value = value.item()
    try:
        result = float(value)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be a real number, got {name}={value!r}") from err
    if math.isnan(result):
        raise ValueError(f"{name} must not be NaN, got {name}={value}")
    return result


class RankBasedSampler(Sampler):
    r"""Rank-based prioritized sampler (Schaul et al., 2016) for TorchRL replay buffers.

    Transition k is sampled with probability :math:`P(k) = \mathrm{rank}(k)^{-\alpha} /
    \sum_{j=1}^{S} j^{-\alpha}` over the S filled slots, rank 1 being the largest priority
    :math:`|\delta| + \epsilon`. The exact power-law CDF (it depends only on S and α, and is cached)
    is inverted with one stratified uniform per batch element, so a batch of 1024 at S = 1e6 draws
    rank 1 about 5 times, as the law says (the classic "K equal segments" scheme cannot). Sampled
    ranks are mapped to storage slots through the current sort order of the priorities.

    The returned info holds ``"priority_weight"``: :math:`\omega = (S P(k))^{-\beta}` divided by
    its batch maximum (``normalize_by="batch"``) or by the weight of the lowest rank S
    (``normalize_by="global"``); the buffer adds ``"index"``, as with
    :class:`~torchrl.data.PrioritizedSampler`.

    New transitions (``mark_update``, called by every TorchRL writer) enter with the largest raw
    priority seen so far and are ranked at once. By default (``rerank_every=1``) every
    :meth:`update_priority` call is ranked at once, so the next sample follows it, as with
    TorchRL's ``PrioritizedSampler``. ``rerank_every=N`` (N > 1) is the lagged mode: updates of
    already ranked slots are folded into the sort order every N calls, which is cheaper and lets a
    slot keep its old rank for up to N - 1 later calls. Both modes update an incremental, compiled index of
    (priority, slot) keys instead of re-sorting all S priorities; the law (its CDF, inverse and weights) is a
    :class:`~flock_torchrl.replay.PowerLawRanks`.

    :meth:`sample_per_agent` draws N batches (one per agent) from the same ranking in one call;
    :meth:`update_priority` takes their ``[N, K]`` indices and priorities in one call, applied in
    agent order (a later agent's value of a slot wins).

    The class is registered as a virtual subclass of :class:`~torchrl.data.PrioritizedSampler`
    (it implements that interface: ``update_priority``, ``mark_update``, ``default_priority``,
    ``reduction``), so that :meth:`TensorDictReplayBuffer.update_tensordict_priority` and the other
    ``isinstance`` checks in TorchRL treat it as the prioritized sampler it is, without inheriting
    (and allocating) the C++ segment trees.

    Args:
        max_capacity (int): the capacity of the storage (number of slots, > 0).
        alpha (float, optional): the rank exponent α >= 0; 0 is uniform sampling. Defaults to 0.7.
        beta (float, optional): the importance-sampling exponent β in [0, 1]; an attribute that
            :class:`~torchrl.data.replay_buffers.scheduler.LinearScheduler` can anneal.
            Defaults to 0.5.
        eps (float, optional): added to ``|priority|`` so that no transition has priority zero.
            Defaults to 1e-6.
        reduction (str, optional): how multi-dimensional priorities (e.g. one td-error per agent,
            ``[B, n_agents]``) are reduced to one per transition: ``"max"``, ``"min"``,
            ``"mean"``, ``"median"`` or ``"sum"``. Defaults to ``"max"``.
        normalize_by (str, optional): ``"batch"`` or ``"global"`` (see above). Defaults to
            ``"batch"``.
        rerank_every (int, optional): every how many :meth:`update_priority` calls the updates
            are folded into the sort order; 1 (exact) ranks every update at once. Defaults to 1.
        merge_threshold (int, optional): how many unmerged insertions plus removals the rank
            index keeps before an O(S) merge. Defaults to ``None``: ``16 * sqrt(max_capacity)``
            (about ``sqrt(S * 256)``, which balances the two costs of the compiled index for
            batches of 1024, measured), at least 1024.
        dtype (torch.dtype, optional): dtype of the stored priorities, ``torch.float32`` or
            ``torch.float64``. Ranking resolves priorities at float32 precision (ties broken by
            slot, higher slot first). Defaults to ``torch.float32``.
        device (torch.device or str, optional): where sampled indices and weights (and :meth:`ranks`,
            :meth:`probabilities`) are returned. The ranking itself always lives on the CPU (compiled); indices
            and priorities given to it are copied there. Defaults to ``None``: the device of the storage once
            known, else the device of the first index written, else CPU.
        exact (bool, optional): deprecated, kept so that configs saved with it still load:
            ``True`` is ``rerank_every=1`` (the default), ``False`` leaves ``rerank_every`` as
            given. Defaults to ``None``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from flock_torchrl.replay import RankBasedSampler
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(1000),
        ...     sampler=RankBasedSampler(1000, alpha=0.7, beta=0.5),
        ...     priority_key="td_error",
        ...     batch_size=64,
        ... )
        >>> _ = rb.extend(TensorDict({"obs": torch.randn(100, 4)}, [100]))
        >>> batch = rb.sample()
        >>> batch["index"].shape, batch["priority_weight"].shape
        (torch.Size([64]), torch.Size([64]))
        >>> batch["td_error"] = torch.rand(64)
        >>> rb.update_tensordict_priority(batch)  # or rb.update_priority(batch["index"], ...)
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float = 0.7,
        beta: float = 0.5,
        eps: float = 1e-6,
        reduction: str = "max",
        normalize_by: str = "batch",
        rerank_every: int = 1,
        merge_threshold: int | None = None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
        exact: bool | None = None,
    ) -> None:
        self._max_capacity = self._check_capacity(max_capacity)
        self._law = PowerLawRanks(_as_python_float(alpha, "alpha"), self._max_capacity)  # owns α and validates it
        self._beta = self._check_beta(beta)
        self._eps = self._check_eps(eps)
        if reduction not in _REDUCTIONS:
            raise ValueError(f"reduction must be one of {_REDUCTIONS}, got reduction={reduction!r}")
        self.reduction = reduction
        if normalize_by not in NORMALIZATIONS:
            raise ValueError(
                f"normalize_by must be one of {NORMALIZATIONS}, got normalize_by={normalize_by!r}"
            )
        self.normalize_by = normalize_by
        self._rerank_every = self._check_rerank_every(rerank_every, exact)
        if merge_threshold is None:
            # Balances the O(pending) work of every update against the O(S) merge. At S = 1e6, batch 1024, the
            # compiled index's sample + update took 964-973 us with 16k against 990-1017 with 32k (the NumPy
            # index's earlier optimum, within noise there too) and more above.
            merge_threshold = max(1024, int(16 * math.sqrt(self._max_capacity)))
        if isinstance(merge_threshold, bool) or not isinstance(merge_threshold, int):
            raise TypeError(f"merge_threshold must be an int, got merge_threshold={merge_threshold!r}")
        if merge_threshold < 1:
            raise ValueError(f"merge_threshold must be >= 1, got merge_threshold={merge_threshold}")
        self._merge_threshold = merge_threshold
        if dtype not in _DTYPES:
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got dtype={dtype}")
        self.dtype = dtype
        self._requested_device = None if device is None else torch.device(device)
        self._device = self._requested_device or torch.device("cpu")
        self._init_state()

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _check_capacity(max_capacity: int) -> int:
        if isinstance(max_capacity, bool) or not isinstance(max_capacity, int):
            raise TypeError(f"max_capacity must be an int, got max_capacity={max_capacity!r}")
        if not 0 < max_capacity <= MAX_SLOTS:
            raise ValueError(f"max_capacity must be in [1, {MAX_SLOTS}], got max_capacity={max_capacity}")
        return max_capacity

    @staticmethod
    def _check_beta(beta: float) -> float:
        beta = _as_python_float(beta, "beta")
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got beta={beta}")
        return beta

    @staticmethod
    def _check_eps(eps: float) -> float:
        eps = _as_python_float(eps, "eps")
        if not 0.0 <= eps < math.inf:
            raise ValueError(f"eps must be finite and >= 0, got eps={eps}")
        return eps

    @staticmethod
    def _check_rerank_every(rerank_every: int, exact: bool | None) -> int:
        if isinstance(rerank_every, bool) or not isinstance(rerank_every, int):
            raise TypeError(f"rerank_every must be an int, got rerank_every={rerank_every!r}")
        if rerank_every < 1:
            raise ValueError(f"rerank_every must be >= 1, got rerank_every={rerank_every}")
        if exact is not None:
            warnings.warn("RankBasedSampler(exact=...) is deprecated: rerank_every alone sets the mode "
                          "(1 = exact, the default)", DeprecationWarning, stacklevel=3)
            if exact and rerank_every != 1:
                raise ValueError(f"exact=True contradicts rerank_every={rerank_every}; pass rerank_every=1")
        return rerank_every

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        # All on the CPU: the compiled index and kernels read and write these tensors' NumPy views.
        self._priority: torch.Tensor | None = None  # current |δ| + eps per slot
        self._slot_key: torch.Tensor | None = None  # key at which each slot is ranked, or -1
        self._index = RankIndex(self._merge_threshold)
        self._max_priority: float | None = None  # largest raw |δ| seen since the last reset
        self._pending: list[np.ndarray] = []  # slots updated since the last re-rank (lagged mode)
        self._updates_since_rerank = 0
        self._written_end = 0  # one past the largest slot ever written

    def _allocate(self) -> None:
        if self._priority is None:
            self._priority = torch.zeros(self._max_capacity, dtype=self.dtype)
            self._slot_key = torch.full((self._max_capacity,), _UNRANKED, dtype=torch.int64)

    def _empty(self) -> None:
        self._init_state()

    def _follow(self, storage: Storage | None = None, index: Any = None) -> None:
        """Returns results on the storage's device (or, before any storage is seen, the first index's)."""
        if self._requested_device is not None:
            return
        device = getattr(storage, "device", None) if storage is not None else None
        if device is None or device == "auto":
            if self._priority is not None or not isinstance(index, torch.Tensor):
                return
            device = index.device
        self._device = torch.device(device)

    # ------------------------------------------------------------------ properties
    @property
    def max_size(self) -> int:
        """The capacity the sampler was built for."""
        return self._max_capacity

    @property
    def device(self) -> torch.device:
        """Where sampled indices and weights are returned (the ranking is kept on the CPU)."""
        return self._device

    @property
    def alpha(self) -> float:
        """The rank exponent α (0 = uniform)."""
        return self._law.alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        self._law.alpha = _as_python_float(value, "alpha")

    @property
    def beta(self) -> float:
        """The importance-sampling exponent β; ``LinearScheduler`` may set it (cast to float)."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = self._check_beta(value)

    @property
    def eps(self) -> float:
        """The constant added to ``|priority|``."""
        return self._eps

    @property
    def rerank_every(self) -> int:
        """How many priority updates the sort order may lag behind (1 = exact)."""
        return self._rerank_every

    @property
    def exact(self) -> bool:
        """Whether every update is ranked at once."""
        return self._rerank_every == 1

    @property
    def default_priority(self) -> float:
        """The raw priority given to new transitions: the largest seen so far (1.0 at first)."""
        return 1.0 if self._max_priority is None else self._max_priority

    def __len__(self) -> int:
        return len(self._index)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(max_capacity={self._max_capacity}, alpha={self.alpha}, "
            f"beta={self._beta}, eps={self._eps}, reduction={self.reduction!r}, "
            f"normalize_by={self.normalize_by!r}, rerank_every={self._rerank_every}, "
            f"size={len(self)})"
        )

    # ------------------------------------------------------------------ sampling
    @torch.no_grad()
    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        """Draws ``batch_size`` storage indices by rank and their importance weights.

        Args:
            storage (Storage): the storage to sample from.
            batch_size (int): the number of indices.

        Returns:
            ``(index, {"priority_weight": weight})``, like :class:`~torchrl.data.PrioritizedSampler`.
        """
        slots, weight = self._draw(storage, batch_size, 1)
        if getattr(storage, "ndim", 1) > 1:
            return torch.unravel_index(slots[0], storage.shape), {"priority_weight": weight[0]}
        return slots[0], {"priority_weight": weight[0]}

    @torch.no_grad()
    def sample_per_agent(self, storage: Storage, batch_size: int, n_agents: int) -> tuple[torch.Tensor, dict]:
        """Draws ``n_agents`` independent batches from the current ranking in one call.

        Row ``i`` is exactly what the ``i``-th of ``n_agents`` consecutive :meth:`sample` calls
        would return with no update in between (same generator state): every batch comes from the
        priorities as they are before this round's updates. Pass the ``[n_agents, batch_size]``
        indices and priorities back to :meth:`update_priority` in one call.

        Args:
            storage (Storage): the storage to sample from.
            batch_size (int): the size K of each batch.
            n_agents (int): the number N of batches.

        Returns:
            ``(index, {"priority_weight": weight})`` with ``index`` and ``weight`` of shape
            ``[N, K]`` (for a multi-dimensional storage, ``index`` is a tuple of ``[N, K]``
            coordinates); each row's weights are normalized on their own.

        Examples:
            >>> from tensordict import TensorDict
            >>> from torchrl.data import LazyTensorStorage
            >>> storage = LazyTensorStorage(100)
            >>> storage.set(torch.arange(100), TensorDict({"x": torch.zeros(100)}, [100]))
            >>> sampler = RankBasedSampler(100)
            >>> sampler.mark_update(torch.arange(100))
            >>> index, info = sampler.sample_per_agent(storage, 32, 3)
            >>> index.shape, info["priority_weight"].shape
            (torch.Size([3, 32]), torch.Size([3, 32]))
            >>> sampler.update_priority(index, torch.rand(3, 32))  # agent 0's, then 1's, then 2's
        """
        if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
            raise ValueError(f"n_agents must be a positive int, got n_agents={n_agents!r}")
        slots, weight = self._draw(storage, batch_size, n_agents)
        if getattr(storage, "ndim", 1) > 1:
            return torch.unravel_index(slots, storage.shape), {"priority_weight": weight}
        return slots, {"priority_weight": weight}

    def _draw(self, storage: Storage, batch_size: int, n_batches: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``n_batches`` rows of ``batch_size`` flat slots and their weights, from one ranking."""
        self._follow(storage)
        if len(storage) == 0:
            raise RuntimeError(_EMPTY_STORAGE_ERROR)
        if not len(self._index):
            logger.debug("no ranked slot: ranking the %d stored items at default priority", len(storage))
            self.mark_update(torch.arange(len(storage)))
        size, law = len(self._index), self._law
        draws = [law.draw(size, batch_size, generator=self._rng, device=self._device) for _ in range(n_batches)]
        # Ascending ranks per batch keep the index's searches cache-friendly; each batch is shuffled afterwards.
        # Remembering the base positions speeds up the update that follows.
        ranks = np.concatenate([rank for rank, _ in draws]) if n_batches > 1 else draws[0][0]
        keys = self._index.lookup(size - 1 - ranks, remember=self.exact).reshape(n_batches, batch_size)
        slots = np.empty((n_batches, batch_size), dtype=np.int64)
        weights = np.empty((n_batches, batch_size), dtype=_DTYPES[self.dtype])
        for row, (rank, order) in enumerate(draws):
            slots[row] = keys[row][order] & SLOT_MASK
            weights[row] = law.importance_weights(rank, size, self._beta, self.normalize_by)[order]
        return as_tensor(slots).to(self._device), as_tensor(weights).to(self._device)

    def probabilities(self) -> torch.Tensor:
        """``P`` of every slot under the current ranking (0 for unranked slots), float64."""
        result = torch.zeros(self._max_capacity, dtype=torch.float64)
        size = len(self._index)
        if size:
            result[self.ranks()] = self._law.probabilities(size)
        return result.to(self._device)

    def ranks(self) -> torch.Tensor:
        """The slots in rank order (rank 1 first) under the current ranking."""
        return key_slots(self._index.keys()).flip(0).to(self._device)

    # ------------------------------------------------------------------ priorities
    def _flat_index(self, index: Any, storage: Storage | None) -> tuple[torch.Tensor, tuple[int, ...]]:
        """Flat slots in row-major (agent) order, and the shape of the batch of indices."""
        if isinstance(index, tuple):
            index = torch.stack([torch.as_tensor(i) for i in index], -1)
        index = torch.as_tensor(index)
        if index.dtype.is_floating_point or index.dtype == torch.bool:
            raise TypeError(f"index must hold integers, got dtype {index.dtype}")
        index = index.to("cpu", torch.int64)
        shape = getattr(storage, "shape", None) if storage is not None else None
        if index.ndim > 1 and getattr(storage, "ndim", 1) > 1 and shape is not None:
            if index.shape[-1] != len(shape):
                raise ValueError(
                    f"index of shape {tuple(index.shape)} does not match storage shape {tuple(shape)}"
                )
            strides = torch.tensor([math.prod(shape[d + 1 :]) for d in range(len(shape))])
            skipped = (index == _SKIPPED_INDEX).any(-1)
            index = torch.where(skipped, _SKIPPED_INDEX, (index * strides).sum(-1))
        # A [N, K] index on a flat storage is N batches (one per agent), applied in row order.
        return index.reshape(-1), tuple(index.shape)

    def _flat_priority(self, priority: Any, batch_shape: tuple[int, ...]) -> torch.Tensor:
        """One priority per flat index: a scalar, one per index, or ``[*batch_shape, ...]`` reduced."""
        priority = torch.as_tensor(priority).detach().cpu()
        if priority.dtype == torch.bool or priority.is_complex():
            raise TypeError(f"priority must hold real numbers, got dtype {priority.dtype}")
        count = math.prod(batch_shape)
        if priority.numel() == 1:
            return priority.reshape(1).expand(count)
        if priority.numel() == count:
            return priority.reshape(count)
        leading = tuple(priority.shape[: len(batch_shape)])
        if count and leading in (batch_shape, (count,)) and priority.numel() % count == 0:
            per_item = priority.reshape(count, -1)
            if not per_item.dtype.is_floating_point:
                per_item = per_item.to(torch.float64)
            reduce = getattr(torch, {"max": "amax", "min": "amin"}.get(self.reduction, self.reduction))
            reduced = reduce(per_item, dim=1)
            return reduced.values if isinstance(reduced, tuple) else reduced
        raise ValueError(
            f"priority of shape {tuple(priority.shape)} does not match {count} indices"
        )

    def _check_index_range(self, low: int, high: int) -> None:
        if low < 0 or high >= self._max_capacity:
            bad = low if low < 0 else high
            raise ValueError(f"index out of range [0, {self._max_capacity}): got index {bad}")

    def _rekey(self, slots: np.ndarray, only_unranked: bool = False) -> None:
        """Moves the distinct ``slots`` (``-1`` skipped) to the ranks of their current priorities."""
        removed, inserted = _compiled.rekey(
            slots, self._priority.numpy(), self._slot_key.numpy(), _SKIPPED_INDEX, _UNRANKED, only_unranked
        )
        self._index.replace(removed, inserted)

    def _rerank(self) -> None:
        """Folds every pending update into the sort order."""
        pending, self._pending = self._pending, []
        self._updates_since_rerank = 0
        if not pending:
            return
        if sum(index.size for index in pending) <= self._merge_threshold:
            self._rekey(np.concatenate(pending))
            return
        # Many updates: one sort of every ranked slot is cheaper than moving them one by one.
        end = self._written_end
        if len(self._index) == end:  # the ranked slots are exactly 0..end-1
            slots = torch.arange(end)
            keys = make_keys(self._priority[:end], slots, out=self._slot_key[:end])
        else:
            slots = (self._slot_key[:end] != _UNRANKED).nonzero().squeeze(-1)
            keys = make_keys(self._priority[slots], slots)
            self._slot_key[slots] = keys
        self._index.rebuild(keys)

    @torch.no_grad()
    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        """Sets the priority of ``index`` to ``|priority| + eps``.

        Args:
            index (int or torch.Tensor): storage indices; ``-1`` entries are skipped (TorchRL's
                ``MaxValueWriter`` convention). With a multi-dimensional storage, ``[B, ndim]``
                indices are accepted together with ``storage``. An ``[N, K]`` index on a flat
                storage is N batches (e.g. from :meth:`sample_per_agent`), applied in row order:
                the same priorities, maximum and ranking as N consecutive calls, one per row (a
                slot given several times keeps its last value). In lagged mode the call counts
                as one update towards ``rerank_every``.
            priority (float or torch.Tensor): a scalar, one value per index, or ``[*index.shape,
                ...]`` values reduced per index with :attr:`reduction` (e.g. per-agent td-errors).

        Keyword Args:
            storage (Storage, optional): the storage, to map multi-dimensional indices.

        Raises:
            ValueError: for an index outside ``[0, max_capacity)`` or a NaN/inf priority.
        """
        self._update(index, priority, storage, immediate=False)

    @torch.no_grad()
    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        """Gives newly written slots the current maximum priority and ranks them at once."""
        self._update(index, self.default_priority, storage, immediate=True)

    def _update(self, index: Any, priority: Any, storage: Storage | None, immediate: bool) -> None:
        self._follow(storage, index)
        index, batch_shape = self._flat_index(index, storage)
        priority = self._flat_priority(priority, batch_shape)
        index = index.contiguous().numpy()
        if not index.size:
            return
        count, low, high, peak, bad = _compiled.check_priorities(
            index, priority.to(torch.float64).contiguous().numpy(), _SKIPPED_INDEX
        )
        if not count:
            return
        self._check_index_range(low, high)
        if bad >= 0:
            raise ValueError(f"priority must be finite, got priority={priority[bad].item()}")
        self._written_end = max(self._written_end, high + 1)
        self._allocate()
        if self._max_priority is None or peak > self._max_priority:
            self._max_priority = float(peak)
        # In order: a slot given several times keeps its last value, as consecutive updates would.
        eps = np.array([self._eps], dtype=_DTYPES[self.dtype])
        value = priority.to(self.dtype).contiguous().numpy()
        _compiled.write_priorities(index, value, eps, self._priority.numpy(), _SKIPPED_INDEX)
        if immediate or self._rerank_every == 1:
            self._rekey(index)
            return
        if len(self._index) != self._written_end:  # a slot entering the buffer is ranked at once in every mode
            self._rekey(index, only_unranked=True)
        self._pending.append(index[index != _SKIPPED_INDEX])
        self._updates_since_rerank += 1
        if self._updates_since_rerank >= self._rerank_every:
            self._rerank()

    def rerank(self) -> None:
        """Folds the pending (lagged) priority updates into the sort order now."""
        self._rerank()

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """The sampler state as CPU tensors and Python numbers (``torch.load(weights_only=True)``).

        Holds, for every written slot, its current priority and the priority it is ranked at (they
        differ for lagged updates), the pending updates and the lag counter, so that a loaded
        sampler ranks, lags and samples exactly like this one.
        """
        if self._priority is None:
            slots = torch.empty(0, dtype=torch.int64)
            priority = torch.empty(0, dtype=self.dtype)
            ranked = torch.empty(0, dtype=torch.float32)
        else:
            slots = (self._slot_key[: self._written_end] != _UNRANKED).nonzero().squeeze(-1)
            priority = self._priority[slots]
            ranked = key_priorities(self._slot_key[slots])
        pending = np.concatenate(self._pending) if self._pending else np.empty(0, dtype=np.int64)
        return {
            "max_capacity": int(self._max_capacity),
            "alpha": self.alpha,
            "beta": float(self._beta),
            "eps": float(self._eps),
            "max_priority": -1.0 if self._max_priority is None else float(self._max_priority),
            "updates_since_rerank": int(self._updates_since_rerank),
            "slots": slots,
            "priority": priority,
            "ranked_priority": ranked,
            "pending": as_tensor(pending),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores :meth:`state_dict` output: same ranking, same lag, same samples for a seed."""
        capacity = int(state_dict["max_capacity"])
        if capacity != self._max_capacity:
            raise ValueError(
                f"state_dict has max_capacity={capacity} but this sampler has {self._max_capacity}"
            )
        self.alpha = state_dict["alpha"]
        self.beta = state_dict["beta"]
        self._eps = self._check_eps(state_dict["eps"])
        self._init_state()
        max_priority = float(state_dict["max_priority"])
        self._max_priority = None if max_priority < 0 else max_priority
        slots = state_dict["slots"].to("cpu", torch.int64)
        if slots.numel():
            self._allocate()
            self._priority[slots] = state_dict["priority"].to("cpu", self.dtype)
            keys = make_keys(state_dict["ranked_priority"].to("cpu"), slots)
            self._slot_key[slots] = keys
            self._index.rebuild(keys)
            self._written_end = int(slots.max().item()) + 1
        pending = state_dict["pending"].to("cpu", torch.int64).numpy().copy()
        self._pending = [pending] if pending.size else []
        self._updates_since_rerank = int(state_dict["updates_since_rerank"])
        if self._pending and (self.exact or self._updates_since_rerank >= self._rerank_every):
            self._rerank()  # e.g. a lagged sampler's state loaded into an exact one

    def dumps(self, path: str | Path) -> None:
        """Saves :meth:`state_dict` under the directory ``path`` (used by ``rb.dumps``)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / _STATE_FILE)

    def loads(self, path: str | Path) -> None:
        """Loads what :meth:`dumps` saved under ``path`` (used by ``rb.loads``)."""
        state = torch.load(Path(path) / _STATE_FILE, weights_only=True, map_location="cpu")
        self.load_state_dict(state)


# RankBasedSampler implements PrioritizedSampler's public interface; registering it as a virtual
# subclass makes TorchRL's ``isinstance(sampler, PrioritizedSampler)`` checks (which gate
# ``TensorDictReplayBuffer.update_tensordict_priority``) accept it without inheriting the trees.
PrioritizedSampler.register(RankBasedSampler)
