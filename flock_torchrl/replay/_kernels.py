"""Numba kernels of the replay hot paths on CPU: the rank index, the exact update and the rank law's inverse CDF.

The index kernels serve :mod:`flock_torchrl.replay.compiled_index`, whose layout is the one of
:class:`~flock_torchrl.replay.rank_index.RankIndex` with one patch level: ``base``, a sorted array padded to whole
fence blocks (the largest int64 beyond its ``n_base`` keys) with ``fence``, its every ``FENCE_STRIDE``-th key;
``dead``, the sorted base positions of removed keys; ``delta``, the sorted inserted keys, with ``delta_base`` (how
many base keys are smaller than each: non-decreasing) and ``live`` (each one's position in the live sequence).
``dead_rank[i] = dead[i] - i`` counts the surviving base keys before ``dead[i]``.

Each kernel is one pass of loops where the NumPy version runs a dozen array calls: at S = 1e6 and batches of 1024
those calls' fixed costs, not their arithmetic, were most of a sample + update. :func:`check_priorities` and
:func:`write_and_rank` are the sampler's exact update; :func:`tail_invert` inverts the rank law's CDF from the
closed form of ``power_law._TailInverse``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from flock_torchrl.replay._backend import FENCE_STRIDE

__all__ = [
    "keys_at", "sorted_by_key", "classify_removed", "base_ranks", "apply_patch", "merge_into_base", "tail_invert",
    "check_priorities", "write_and_rank",
]

_NOT_FOUND = -2
_IN_DELTA = -1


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


@njit(cache=True, nogil=True, inline="always")
def _log_rank(excess: float, alpha: float, floor: float) -> float:
    one_minus = 1.0 - alpha
    if abs(one_minus) < 1e-12:
        return excess
    argument = excess * one_minus
    if one_minus < 0 and argument < floor:
        argument = floor
    return np.log1p(argument) / one_minus


_MAX_WALK = 64  # steps from the closed-form estimate before falling back to a binary search


@njit(cache=True, nogil=True)
def tail_invert(
    cdf: np.ndarray,
    mass: np.ndarray,
    size: int,
    head: int,
    alpha: float,
    constant: float,
    floor: float,
    out: np.ndarray,
) -> None:
    """``searchsorted(cdf[:size], mass, side="right")`` clamped to ``size - 1``, per mass.

    In the head a binary search; beyond it the closed-form inverse of ``power_law._TailInverse``
    (``W(k) ≈ constant + F(k)``, within about one rank) is only a starting point: the answer is
    walked to from there on the cached CDF itself, so it is exactly the binary search's (which
    serves if the walk is long).
    """
    head_edge = cdf[head - 1]
    # The estimates first (no memory reads), so that the walks below do not wait on them.
    for i in range(mass.size):
        value = mass[i]
        if value < head_edge:
            out[i] = _upper_bound(cdf, head, value)
        else:
            estimate = np.exp(_log_rank(value - constant, alpha, floor))
            out[i] = int(min(estimate, float(size))) if estimate > head else head
    for i in range(mass.size):
        value = mass[i]
        rank = out[i]
        if value >= head_edge:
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
def write_and_rank(
    index: np.ndarray,
    value: np.ndarray,
    eps: np.ndarray,
    priority: np.ndarray,
    slot_key: np.ndarray,
    skipped: int,
    unranked: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Writes ``|value| + eps`` at every index (in order: a repeated index keeps its last value),
    then re-keys each distinct index: returns the keys to remove from the rank index (those the
    slots were ranked at, unranked slots have none) and the keys to insert, and stores the new keys
    in ``slot_key``. ``value`` and ``eps`` have ``priority``'s dtype; keys are as ``make_keys``."""
    for i in range(index.size):
        if index[i] != skipped:
            priority[index[i]] = abs(value[i]) + eps[0]
    slots = np.sort(index)
    distinct = np.empty(slots.size, dtype=np.int64)
    count = 0
    for i in range(slots.size):
        if slots[i] != skipped and (count == 0 or slots[i] != distinct[count - 1]):
            distinct[count] = slots[i]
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
