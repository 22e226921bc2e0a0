"""The CPU rank index, compiled: :class:`RankIndex`'s contract at a few fixed costs per call.

:class:`~flock_torchrl.replay.rank_index.RankIndex` keeps the ranking as a sorted base array and a
patch of removals and insertions over it, and runs on NumPy or torch arrays. Its operations are a
few dozen array calls each; at S = 1e6 and batches of 1024 their fixed costs are most of a
prioritized sample + update. :class:`CompiledRankIndex` keeps the same layout (one patch) and runs
each operation as one or two Numba kernels (:mod:`flock_torchrl.replay._kernels`) that walk
the sorted arrays in linear passes. It is CPU-only; :func:`make_rank_index` picks it on CPU when
Numba imports, and :class:`RankIndex` otherwise.
"""
from __future__ import annotations

import numpy as np
import torch

from flock_torchrl.replay._backend import FENCE_STRIDE, array_ops, padded_keys
from flock_torchrl.replay.rank_index import RankIndex

try:
    from flock_torchrl.replay import _kernels as kernels
except ImportError:  # Numba missing or broken on this platform: the NumPy index serves
    kernels = None

__all__ = ["CompiledRankIndex", "make_rank_index"]

_EMPTY = np.empty(0, dtype=np.int64)


def make_rank_index(merge_threshold: int, device: torch.device | str | None = None) -> RankIndex | CompiledRankIndex:
    """The rank index for ``device``: :class:`CompiledRankIndex` on CPU when Numba imports, else
    :class:`~flock_torchrl.replay.rank_index.RankIndex` (NumPy on CPU, torch on other devices)."""
    device = torch.device("cpu") if device is None else torch.device(device)
    if device.type == "cpu" and kernels is not None:
        return CompiledRankIndex(merge_threshold)
    return RankIndex(merge_threshold, device)


_as_keys = array_ops(torch.device("cpu")).array  # int64 NumPy array of a tensor or array (a view when possible)


class CompiledRankIndex:
    """A sorted set of unique non-negative int64 keys with batched replacement and order-statistic
    lookup, on CPU: the same contract and results as :class:`~flock_torchrl.replay.rank_index.RankIndex`.

    Args:
        merge_threshold (int): how many pending insertions plus removals are kept in the patch
            before they are merged into the base array (one O(S) pass).

    Examples:
        >>> index = CompiledRankIndex(merge_threshold=4)
        >>> index.rebuild(torch.tensor([30, 10, 20]))
        >>> index.replace(torch.tensor([20]), torch.tensor([40, 5]))
        >>> index.keys_at(torch.arange(len(index)))
        tensor([ 5, 10, 30, 40])
    """

    def __init__(self, merge_threshold: int) -> None:
        if kernels is None:
            raise ImportError("CompiledRankIndex needs numba; use RankIndex (make_rank_index picks it)")
        if merge_threshold < 1:
            raise ValueError(f"merge_threshold must be >= 1, got merge_threshold={merge_threshold}")
        self.merge_threshold = int(merge_threshold)
        self._set_base(_EMPTY, 0)

    # ------------------------------------------------------------------ state
    def _set_base(self, padded: np.ndarray, size: int) -> None:
        if padded.size == 0:
            padded = padded_keys(0)
        self._base = padded
        self._fence = padded[FENCE_STRIDE - 1 :: FENCE_STRIDE].copy()
        self._n_base = size
        self._reset_patch()

    def _reset_patch(self) -> None:
        self._dead = self._dead_rank = _EMPTY
        self._delta = self._delta_base = self._live = _EMPTY
        self._forget()

    def _forget(self) -> None:
        self._recent_keys = self._recent_base = _EMPTY

    @property
    def device(self) -> torch.device:
        """Always the CPU."""
        return torch.device("cpu")

    def __len__(self) -> int:
        return self._n_base - self._dead.size + self._delta.size

    @property
    def pending(self) -> int:
        """Insertions plus removals not yet merged into the base array."""
        return self._dead.size + self._delta.size

    # ------------------------------------------------------------------ whole-set operations
    def rebuild(self, keys: torch.Tensor) -> None:
        """Replaces the content by ``keys`` (unique, any order) with one sort."""
        ordered = np.sort(_as_keys(keys))
        padded = padded_keys(ordered.size)
        padded[: ordered.size] = ordered
        self._set_base(padded, ordered.size)

    def keys(self) -> torch.Tensor:
        """All keys, ascending."""
        self.merge()
        return torch.from_numpy(self._base[: self._n_base].copy())

    def merge(self) -> None:
        """Folds every pending insertion and removal into the base array (O(S), no sort)."""
        if not self.pending:
            self._forget()
            return
        size = len(self)
        padded = padded_keys(size)
        written = kernels.merge_into_base(
            self._base, self._n_base, self._dead, self._delta, self._delta_base, padded
        )
        assert written == size, "rank index patch out of step with its base"
        self._set_base(padded, size)

    # ------------------------------------------------------------------ batched operations
    def replace(self, removed: torch.Tensor | np.ndarray, inserted: torch.Tensor | np.ndarray) -> None:
        """Removes the present keys ``removed`` and inserts the absent keys ``inserted``.

        Raises:
            KeyError: if a key of ``removed`` is not in the set or is given twice (nothing is changed).
        """
        removed = np.sort(_as_keys(removed))
        inserted = np.sort(_as_keys(inserted))
        delta_removed = np.empty(removed.size, dtype=np.int64)
        new_dead = np.empty(removed.size, dtype=np.int64)
        n_delta_removed, n_new_dead, missing = kernels.classify_removed(
            removed, self._base, self._fence, self._n_base, self._dead, self._dead.size,
            self._delta, self._delta.size, self._recent_keys, self._recent_base, delta_removed, new_dead,
        )  # fmt: skip
        if missing >= 0:
            raise KeyError(f"cannot remove key {int(removed[missing])}: it is not in the index (or is given twice)")
        inserted_base = np.empty(inserted.size, dtype=np.int64)
        kernels.base_ranks(self._base, self._fence, inserted, inserted_base)
        self._dead, self._dead_rank, self._delta, self._delta_base, self._live = kernels.apply_patch(
            self._dead, self._dead.size, new_dead[:n_new_dead], self._delta, self._delta_base,
            self._delta.size, delta_removed[:n_delta_removed], inserted, inserted_base,
        )  # fmt: skip
        self._forget()
        if self.pending > self.merge_threshold:
            self.merge()

    def keys_at(self, positions: torch.Tensor, remember: bool = False) -> torch.Tensor:
        """The keys at ``positions`` (0 = the smallest key) of the live set.

        With ``remember=True`` the keys' places are kept to speed up removing them next.
        """
        return torch.from_numpy(self.lookup(_as_keys(positions), remember))

    def lookup(self, positions: np.ndarray, remember: bool = False) -> np.ndarray:
        """:meth:`keys_at` on int64 NumPy arrays."""
        positions = np.ascontiguousarray(positions, dtype=np.int64)
        keys = np.empty(positions.size, dtype=np.int64)
        base_position = np.empty(positions.size, dtype=np.int64)
        bad = kernels.keys_at(
            self._base, self._dead_rank, self._dead.size, self._delta, self._live, self._delta.size,
            len(self), positions, keys, base_position,
        )  # fmt: skip
        if bad >= 0:
            raise IndexError(f"position {int(positions[bad])} is out of range for {len(self)} keys")
        if remember and positions.size:
            self._recent_keys, self._recent_base = kernels.sorted_by_key(keys, base_position)
        return keys

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(size={len(self)}, pending={self.pending}, "
            f"merge_threshold={self.merge_threshold})"
        )
