"""The compiled CPU paths of rank-based replay (Numba): the rank index, the exact update and the inverse CDF.

Private: :class:`~flock_torchrl.replay.RankBasedSampler` and :class:`~flock_torchrl.replay.PowerLawRanks` are
the public faces; this module is their speed, one kernel of linear passes where array code runs a dozen calls
(at S = 1e6 and batches of 1024 those calls' fixed costs, not their arithmetic, were most of a sample + update).

**Keys.** A slot's priority, rounded to float32 (non-negative floats order like their bit patterns), is packed
with the slot into one int64 key ``(bits << 32) | slot``: keys are unique, sort by priority, ties by slot.

**The index** (:class:`RankIndex`) is a sorted set of keys answering "which key has rank r?": ``base``, a sorted
array padded to whole fence blocks (the largest int64 beyond its ``n_base`` keys) with ``fence``, its every
``FENCE_STRIDE``-th key (125 KB at S = 1e6: it stays in cache where the 8 MB base does not); and a patch over it,
``dead``, the sorted base positions of removed keys, and ``delta``, the sorted inserted keys with ``delta_base``
(how many base keys are smaller than each: non-decreasing) and ``live`` (each one's position in the live set).
``dead_rank[i] = dead[i] - i`` counts the surviving base keys before ``dead[i]``. When the patch outgrows
``merge_threshold`` it is merged into a new base in one O(S) pass, without sorting.
"""
from __future__ import annotations

import numpy as np
import torch
from numba import njit

__all__ = [
    "RankIndex", "make_keys", "key_slots", "key_priorities", "as_tensor", "SLOT_MASK", "MAX_SLOTS",
    "invert_cdf", "tail_estimate", "check_priorities", "write_priorities", "rekey",
]

SLOT_BITS = 32
SLOT_MASK = (1 << SLOT_BITS) - 1
MAX_SLOTS = 1 << SLOT_BITS
# 64 keys are 8 cache lines: a search is a cached one in the fence, then 6 probes in one block.
FENCE_STRIDE = 64
_PAD_KEY = np.iinfo(np.int64).max  # above every key (priorities are finite)
_NOT_FOUND = -2
_IN_DELTA = -1
_EMPTY = np.empty(0, dtype=np.int64)


def make_keys(priorities: torch.Tensor, slots: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """Packs non-negative ``priorities`` (rounded to float32) and ``slots`` into sortable int64 keys.

    Examples:
        >>> make_keys(torch.tensor([0.5, 2.0, 0.5]), torch.arange(3)).argsort().tolist()
        [0, 2, 1]
    """
    bits = priorities.to(torch.float32).view(torch.int32)
    if out is None:
        out = bits.to(torch.int64)
    else:
        out.copy_(bits)
    return out.bitwise_left_shift_(SLOT_BITS).bitwise_or_(slots)


def key_slots(keys: torch.Tensor) -> torch.Tensor:
    """The slot stored in each key."""
    return keys & SLOT_MASK


def key_priorities(keys: torch.Tensor) -> torch.Tensor:
    """The float32 priority stored in each key."""
    return (keys >> SLOT_BITS).to(torch.int32).view(torch.float32)


def _as_keys(values: torch.Tensor | np.ndarray) -> np.ndarray:
    """An int64 NumPy array of a tensor or an array (a view when possible)."""
    if isinstance(values, np.ndarray):
        return values.astype(np.int64, copy=False)
    return values.detach().to("cpu", torch.int64).contiguous().numpy()


def as_tensor(array: np.ndarray) -> torch.Tensor:
    """``torch.from_numpy(array)`` (shared memory), with the usual strides for an empty array too (NumPy gives an
    empty array stride 0, which e.g. ``Tensor.view(dtype)`` refuses)."""
    tensor = torch.from_numpy(array)
    return tensor if array.size else tensor.new_empty(array.shape)


def _padded_keys(size: int) -> np.ndarray:
    """Room for ``size`` keys in whole fence blocks (at least one pad key), the padding filled in."""
    padded = np.empty((size // FENCE_STRIDE + 1) * FENCE_STRIDE, dtype=np.int64)
    padded[size:] = _PAD_KEY
    return padded


# --------------------------------------------------------------------------- index kernels
@njit(cache=True, nogil=True, inline="always")
def _lower_bound(values: np.ndarray, count: int, query: int) -> int:
    """The first ``i < count`` with ``values[i] >= query`` (``count`` if none)."""
    low, high = 0, count
    while low < high:
        middle = (low + high) >> 1
        if values[middle] < query:
            low = middle + 1
        else:
            high = middle
    return low


@njit(cache=True, nogil=True, inline="always")
def _upper_bound(values: np.ndarray, count: int, query: int | float) -> int:
    """The first ``i < count`` with ``values[i] > query`` (``count`` if none); compiled for int keys and float
    CDF values alike."""
    low, high = 0, count
    while low < high:
        middle = (low + high) >> 1
        if values[middle] <= query:
            low = middle + 1
        else:
            high = middle
    return low


@njit(cache=True, nogil=True, inline="always")
def _fenced_lower_bound(base: np.ndarray, fence: np.ndarray, query: int) -> int:
    """How many base keys are smaller than ``query``: the fence (cache-resident) finds the block,
    six probes inside it find the position."""
    position = _lower_bound(fence, fence.size, query) * FENCE_STRIDE
    step = FENCE_STRIDE // 2
    while step:
        if base[position + step - 1] < query:
            position += step
        step >>= 1
    return position


@njit(cache=True, nogil=True)
def keys_at(
    base: np.ndarray,
    dead_rank: np.ndarray,
    n_dead: int,
    delta: np.ndarray,
    live: np.ndarray,
    n_delta: int,
    size: int,
    positions: np.ndarray,
    out_keys: np.ndarray,
    out_base: np.ndarray,
) -> int:
    """Writes the key at each live position and its base position (``-1`` for a delta key).

    Returns the index of the first position outside ``[0, size)``, or ``-1`` if all are valid.
    """
    for i in range(positions.size):
        position = positions[i]
        if position < 0 or position >= size:
            return i
        before = _lower_bound(live, n_delta, position)
        if before < n_delta and live[before] == position:
            out_keys[i] = delta[before]
            out_base[i] = _IN_DELTA
        else:
            surviving = position - before
            out_base[i] = surviving + _upper_bound(dead_rank, n_dead, surviving)
    # The base reads miss the cache; in a loop of their own they do not wait on each other.
    for i in range(positions.size):
        if out_base[i] != _IN_DELTA:
            out_keys[i] = base[out_base[i]]
    return -1


@njit(cache=True, nogil=True)
def sorted_by_key(keys: np.ndarray, base_position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``keys`` ascending with their base positions: one reversal for the descending keys of one
    sampled batch, a sort otherwise (several batches)."""
    descending, ascending = True, True
    for i in range(1, keys.size):
        if keys[i] > keys[i - 1]:
            descending = False
        elif keys[i] < keys[i - 1]:
            ascending = False
    if ascending:
        return keys.copy(), base_position.copy()
    if descending:
        return keys[::-1].copy(), base_position[::-1].copy()
    order = np.argsort(keys)
    return keys[order], base_position[order]


@njit(cache=True, nogil=True)
def classify_removed(
    removed: np.ndarray,
    base: np.ndarray,
    fence: np.ndarray,
    n_base: int,
    dead: np.ndarray,
    n_dead: int,
    delta: np.ndarray,
    n_delta: int,
    recent_keys: np.ndarray,
    recent_base: np.ndarray,
    delta_removed: np.ndarray,
    new_dead: np.ndarray,
) -> tuple[int, int, int]:
    """Splits the sorted ``removed`` keys into delta indices and base positions (both ascending).

    The base position of a key remembered by the last :func:`keys_at` is taken from
    ``recent_keys`` / ``recent_base`` (sorted by key); others are searched. Returns the counts of
    delta and base removals and the index of the first key that is not present or repeats the one
    before it (``-1`` if none).
    """
    n_removed_delta, n_removed_base = 0, 0
    n_recent = recent_keys.size
    for i in range(removed.size):
        key = removed[i]
        if i and key == removed[i - 1]:
            return n_removed_delta, n_removed_base, i
        at = _NOT_FOUND
        if n_recent:
            hit = _lower_bound(recent_keys, n_recent, key)
            if hit < n_recent and recent_keys[hit] == key:
                at = recent_base[hit]
        if at < 0:
            in_delta = _lower_bound(delta, n_delta, key)
            if in_delta < n_delta and delta[in_delta] == key:
                delta_removed[n_removed_delta] = in_delta
                n_removed_delta += 1
                continue
            at = _fenced_lower_bound(base, fence, key)
            if at >= n_base or base[at] != key:
                return n_removed_delta, n_removed_base, i
            is_dead = _lower_bound(dead, n_dead, at)
            if is_dead < n_dead and dead[is_dead] == at:
                return n_removed_delta, n_removed_base, i
        new_dead[n_removed_base] = at
        n_removed_base += 1
    return n_removed_delta, n_removed_base, -1


@njit(cache=True, nogil=True)
def base_ranks(base: np.ndarray, fence: np.ndarray, keys: np.ndarray, out: np.ndarray) -> None:
    """How many base keys are smaller than each key: the fence search for all keys first (it stays
    in cache), then the block searches (one cache miss each, independent of each other)."""
    for i in range(keys.size):
        out[i] = _lower_bound(fence, fence.size, keys[i]) * FENCE_STRIDE
    for i in range(keys.size):
        position, query = out[i], keys[i]
        step = FENCE_STRIDE // 2
        while step:
            if base[position + step - 1] < query:
                position += step
            step >>= 1
        out[i] = position


@njit(cache=True, nogil=True)
def apply_patch(
    dead: np.ndarray,
    n_dead: int,
    new_dead: np.ndarray,
    delta: np.ndarray,
    delta_base: np.ndarray,
    n_delta: int,
    delta_removed: np.ndarray,
    inserted: np.ndarray,
    inserted_base: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The patch after a replacement: ``dead`` with ``new_dead`` merged in, ``delta`` without the
    ``delta_removed`` indices and with the sorted ``inserted`` keys merged in, and the derived
    ``dead_rank`` and ``live``. All inputs are sorted; every pass is linear."""
    merged_dead = np.empty(n_dead + new_dead.size, dtype=np.int64)
    i, j = 0, 0
    for w in range(merged_dead.size):
        if j >= new_dead.size or (i < n_dead and dead[i] < new_dead[j]):
            merged_dead[w] = dead[i]
            i += 1
        else:
            merged_dead[w] = new_dead[j]
            j += 1
    size = n_delta - delta_removed.size + inserted.size
    merged_delta = np.empty(size, dtype=np.int64)
    merged_base = np.empty(size, dtype=np.int64)
    i, j, skip = 0, 0, 0
    for w in range(size):
        while skip < delta_removed.size and delta_removed[skip] == i:
            i += 1
            skip += 1
        if j >= inserted.size or (i < n_delta and delta[i] < inserted[j]):
            merged_delta[w] = delta[i]
            merged_base[w] = delta_base[i]
            i += 1
        else:
            merged_delta[w] = inserted[j]
            merged_base[w] = inserted_base[j]
            j += 1
    dead_rank = np.empty(merged_dead.size, dtype=np.int64)
    for i in range(merged_dead.size):
        dead_rank[i] = merged_dead[i] - i
    live = np.empty(size, dtype=np.int64)
    dead_before = 0
    for w in range(size):
        while dead_before < merged_dead.size and merged_dead[dead_before] < merged_base[w]:
            dead_before += 1
        live[w] = w + merged_base[w] - dead_before
    return merged_dead, dead_rank, merged_delta, merged_base, live


@njit(cache=True, nogil=True)
def merge_into_base(
    base: np.ndarray, n_base: int, dead: np.ndarray, delta: np.ndarray, delta_base: np.ndarray, out: np.ndarray
) -> int:
    """Writes the live keys (base minus ``dead`` plus ``delta``) in order into ``out``; returns
    their count. Between two events (a dead position, a delta key's place ``delta_base``) the base
    is copied as one run."""
    i, d, j, w = 0, 0, 0, 0
    while True:
        next_dead = dead[d] if d < dead.size else n_base
        next_insert = delta_base[j] if j < delta.size else n_base
        stop = min(next_dead, next_insert)
        run = stop - i
        out[w : w + run] = base[i:stop]
        w += run
        i = stop
        if j < delta.size and next_insert == i:
            out[w] = delta[j]
            w += 1
            j += 1
        elif d < dead.size and next_dead == i:
            i += 1
            d += 1
        else:
            return w


# --------------------------------------------------------------------------- the inverse CDF
_ABOVE_MINUS_ONE = np.nextafter(-1.0, 0.0)
_MAX_WALK = 64  # steps from the closed-form estimate before falling back to a binary search


@njit(cache=True, nogil=True)
def tail_estimate(value: float, alpha: float, constant: float) -> float:
    """The rank ``k`` with ``constant + F(k) = value``, ``F(k) = (k^(1-α) - 1)/(1-α)`` (``log k`` at α = 1): the
    closed-form inverse of the power-law CDF beyond its head, within about one rank (see
    :class:`~flock_torchrl.replay.PowerLawRanks`). For α > 1 ``F`` is bounded and rounding may reach its bound:
    the logarithm's argument is kept above -1 there (a huge estimate, clamped, then walked from)."""
    excess = value - constant
    one_minus = 1.0 - alpha
    if abs(one_minus) < 1e-12:
        return np.exp(excess)
    argument = excess * one_minus
    if one_minus < 0 and argument < _ABOVE_MINUS_ONE:
        argument = _ABOVE_MINUS_ONE
    return np.exp(np.log1p(argument) / one_minus)


@njit(cache=True, nogil=True)
def invert_cdf(
    cdf: np.ndarray, mass: np.ndarray, head: int, alpha: float, constant: float, out: np.ndarray
) -> None:
    """``searchsorted(cdf, mass, side="right")`` clamped to ``cdf.size - 1``, per mass, exactly.

    A binary search in the first ``head`` ranks (cache-resident); beyond them :func:`tail_estimate` is only a
    starting point: the answer is walked to on ``cdf`` itself (a binary search if the walk is long), so it is the
    binary search's by construction. All estimates come first, then all walks, so that the walks' cache misses
    overlap.
    """
    size = cdf.size
    head = min(head, size)
    head_edge = cdf[head - 1]
    for i in range(mass.size):
        value = mass[i]
        if value < head_edge or head == size:
            out[i] = _upper_bound(cdf, head, value)
        else:
            estimate = tail_estimate(value, alpha, constant)
            out[i] = int(min(estimate, float(size))) if estimate > head else head
    for i in range(mass.size):
        value = mass[i]
        rank = out[i]
        if value >= head_edge and head < size:
            steps = 0
            while rank < size and cdf[rank] <= value and steps < _MAX_WALK:
                rank += 1
                steps += 1
            while rank > 0 and cdf[rank - 1] > value and steps < _MAX_WALK:
                rank -= 1
                steps += 1
            if steps >= _MAX_WALK:
                rank = _upper_bound(cdf, size, value)
        out[i] = min(rank, size - 1)


# --------------------------------------------------------------------------- the sampler's update
@njit(cache=True, nogil=True)
def check_priorities(index: np.ndarray, value: np.ndarray, skipped: int) -> tuple[int, int, int, float, int]:
    """One pass over an update: the number of entries not ``skipped``, their smallest and largest
    index, the largest ``|value|`` and the position of the first non-finite value (``-1`` if none)."""
    count, low, high, peak, bad = 0, 0, 0, 0.0, -1
    for i in range(index.size):
        slot = index[i]
        if slot == skipped:
            continue
        magnitude = abs(value[i])
        if count == 0:
            low, high = slot, slot
        else:
            low, high = min(low, slot), max(high, slot)
        if not np.isfinite(magnitude):
            if bad < 0:
                bad = i
        elif magnitude > peak:
            peak = magnitude
        count += 1
    return count, low, high, peak, bad


@njit(cache=True, nogil=True)
def write_priorities(index: np.ndarray, value: np.ndarray, eps: np.ndarray, priority: np.ndarray, skipped: int) -> None:
    """Writes ``|value| + eps`` at every index not ``skipped``, in order (a repeated index keeps its last value);
    ``value`` and ``eps`` have ``priority``'s dtype."""
    for i in range(index.size):
        if index[i] != skipped:
            priority[index[i]] = abs(value[i]) + eps[0]


@njit(cache=True, nogil=True)
def rekey(
    index: np.ndarray, priority: np.ndarray, slot_key: np.ndarray, skipped: int, unranked: int, only_unranked: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Re-keys each distinct index not ``skipped`` (with ``only_unranked``: those whose ``slot_key`` is
    ``unranked``) from its priority: returns the keys to remove from the rank index (those the slots were ranked
    at; unranked slots have none) and the keys to insert, and stores the new keys in ``slot_key``. Keys are as
    :func:`make_keys`."""
    slots = np.sort(index)
    distinct = np.empty(slots.size, dtype=np.int64)
    count = 0
    for i in range(slots.size):
        slot = slots[i]
        if slot == skipped or (count and slot == distinct[count - 1]):
            continue
        if only_unranked and slot_key[slot] != unranked:
            continue
        distinct[count] = slot
        count += 1
    rounded = np.empty(count, dtype=np.float32)
    for i in range(count):
        rounded[i] = np.float32(priority[distinct[i]])
    bits = rounded.view(np.int32)
    removed = np.empty(count, dtype=np.int64)
    inserted = np.empty(count, dtype=np.int64)
    n_removed, n_inserted = 0, 0
    for i in range(count):
        slot = distinct[i]
        key = (np.int64(bits[i]) << 32) | slot
        old = slot_key[slot]
        if key != old:
            if old != unranked:
                removed[n_removed] = old
                n_removed += 1
            inserted[n_inserted] = key
            n_inserted += 1
            slot_key[slot] = key
    return removed[:n_removed], inserted[:n_inserted]


# --------------------------------------------------------------------------- the index
class RankIndex:
    """A sorted set of unique non-negative int64 keys with batched replacement and order-statistic lookup.

    Args:
        merge_threshold (int): how many pending insertions plus removals the patch holds before they are merged
            into the base array (one O(S) pass).

    Examples:
        >>> index = RankIndex(merge_threshold=4)
        >>> index.rebuild(torch.tensor([30, 10, 20]))
        >>> index.replace(torch.tensor([20]), torch.tensor([40, 5]))
        >>> index.keys_at(torch.arange(len(index)))
        tensor([ 5, 10, 30, 40])
    """

    def __init__(self, merge_threshold: int) -> None:
        if merge_threshold < 1:
            raise ValueError(f"merge_threshold must be >= 1, got merge_threshold={merge_threshold}")
        self.merge_threshold = int(merge_threshold)
        self._set_base(_padded_keys(0), 0)

    def _set_base(self, padded: np.ndarray, size: int) -> None:
        self._base = padded
        self._fence = padded[FENCE_STRIDE - 1 :: FENCE_STRIDE].copy()
        self._n_base = size
        self._dead = self._dead_rank = _EMPTY
        self._delta = self._delta_base = self._live = _EMPTY
        self._forget()

    def _forget(self) -> None:
        self._recent_keys = self._recent_base = _EMPTY

    def __len__(self) -> int:
        return self._n_base - self._dead.size + self._delta.size

    @property
    def pending(self) -> int:
        """Insertions plus removals not yet merged into the base array."""
        return self._dead.size + self._delta.size

    def rebuild(self, keys: torch.Tensor | np.ndarray) -> None:
        """Replaces the content by ``keys`` (unique, any order) with one sort."""
        ordered = np.sort(_as_keys(keys))
        padded = _padded_keys(ordered.size)
        padded[: ordered.size] = ordered
        self._set_base(padded, ordered.size)

    def keys(self) -> torch.Tensor:
        """All keys, ascending."""
        self.merge()
        return as_tensor(self._base[: self._n_base].copy())

    def merge(self) -> None:
        """Folds every pending insertion and removal into the base array (O(S), no sort)."""
        if not self.pending:
            self._forget()
            return
        size = len(self)
        padded = _padded_keys(size)
        written = merge_into_base(self._base, self._n_base, self._dead, self._delta, self._delta_base, padded)
        assert written == size, "rank index patch out of step with its base"
        self._set_base(padded, size)

    def replace(self, removed: torch.Tensor | np.ndarray, inserted: torch.Tensor | np.ndarray) -> None:
        """Removes the present keys ``removed`` and inserts the absent keys ``inserted``.

        Raises:
            KeyError: if a key of ``removed`` is not in the set or is given twice (nothing is changed).
        """
        removed = np.sort(_as_keys(removed))
        inserted = np.sort(_as_keys(inserted))
        delta_removed = np.empty(removed.size, dtype=np.int64)
        new_dead = np.empty(removed.size, dtype=np.int64)
        n_delta_removed, n_new_dead, missing = classify_removed(
            removed, self._base, self._fence, self._n_base, self._dead, self._dead.size,
            self._delta, self._delta.size, self._recent_keys, self._recent_base, delta_removed, new_dead,
        )  # fmt: skip
        if missing >= 0:
            raise KeyError(f"cannot remove key {int(removed[missing])}: it is not in the index (or is given twice)")
        inserted_base = np.empty(inserted.size, dtype=np.int64)
        base_ranks(self._base, self._fence, inserted, inserted_base)
        self._dead, self._dead_rank, self._delta, self._delta_base, self._live = apply_patch(
            self._dead, self._dead.size, new_dead[:n_new_dead], self._delta, self._delta_base,
            self._delta.size, delta_removed[:n_delta_removed], inserted, inserted_base,
        )  # fmt: skip
        self._forget()
        if self.pending > self.merge_threshold:
            self.merge()

    def keys_at(self, positions: torch.Tensor | np.ndarray, remember: bool = False) -> torch.Tensor:
        """The keys at ``positions`` (0 = the smallest key) of the live set.

        With ``remember=True`` the keys' places are kept to speed up removing them next.

        Raises:
            IndexError: for a position outside ``[0, len(self))``.
        """
        return as_tensor(self.lookup(_as_keys(positions), remember))

    def lookup(self, positions: np.ndarray, remember: bool = False) -> np.ndarray:
        """:meth:`keys_at` on int64 NumPy arrays."""
        positions = np.ascontiguousarray(positions, dtype=np.int64)
        keys = np.empty(positions.size, dtype=np.int64)
        base_position = np.empty(positions.size, dtype=np.int64)
        bad = keys_at(
            self._base, self._dead_rank, self._dead.size, self._delta, self._live, self._delta.size,
            len(self), positions, keys, base_position,
        )  # fmt: skip
        if bad >= 0:
            raise IndexError(f"position {int(positions[bad])} is out of range for {len(self)} keys")
        if remember and positions.size:
            self._recent_keys, self._recent_base = sorted_by_key(keys, base_position)
        return keys

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(size={len(self)}, pending={self.pending}, "
                f"merge_threshold={self.merge_threshold})")
