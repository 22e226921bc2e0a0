"""A sorted set of (priority, slot) keys that answers "which slot holds rank r?" in O(log S).

Rank-based replay needs, at sampling time, the storage slot at a given rank of the current
priorities. Re-sorting all S priorities after every update costs O(S log S) (about 0.1 s for
S = 1e6 on one core with torch), so the ranking is kept as a stack of sorted levels instead:

* the base: one sorted array of keys with a fence (every 64th key), rebuilt rarely;
* patch levels over it, each a difference against the level below: ``dead``, the positions (in
  the lower level) of the keys removed since the patch was last merged down, and ``delta``, the
  sorted keys inserted since, with ``delta_live``, their positions in this level.

The i-th smallest key of a level is found from its ``dead`` and ``delta_live`` with two binary
searches per query, then in the level below. A call rewrites only the small top patch; when it
outgrows its threshold it is merged into the patch below (O(that patch)), and when all patches
together outgrow ``merge_threshold`` they are merged into the base in O(S) (no sort). Each key packs
the float32 bit pattern of a non-negative priority (monotone in the value) into the high 32 bits
and the slot into the low 32 bits, so keys are unique and order by priority, ties by slot.

On CPU the arrays are NumPy arrays (see :mod:`flock_torchrl.replay._backend`); on other devices the
same code runs on torch tensors.
"""
from __future__ import annotations

import torch

from flock_torchrl.replay._backend import SLOT_BITS, SLOT_MASK, Array, ArrayOps, array_ops

__all__ = ["RankIndex", "make_keys", "key_slots", "key_priorities", "MAX_SLOTS"]

MAX_SLOTS = 1 << SLOT_BITS


def make_keys(
    priorities: torch.Tensor, slots: torch.Tensor, out: torch.Tensor | None = None
) -> torch.Tensor:
    """Packs non-negative ``priorities`` (rounded to float32) and ``slots`` into sortable int64 keys.

    For non-negative IEEE floats the bit pattern read as an integer is monotone in the value, so
    the keys sort by priority first and by slot among equal priorities.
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


def _place(ops: ArrayOps, kept: Array, inserted: Array, at: Array, is_kept: Array) -> Array:
    """``kept`` and ``inserted`` interleaved: ``inserted`` at positions ``at``, ``kept`` in the rest."""
    merged = ops.uninitialized(len(is_kept))
    merged[at] = inserted
    merged[is_kept] = kept
    return merged


class _BaseLevel:
    """The bottom of the stack: one sorted array of keys, searched through a cache-resident fence."""

    def __init__(self, ops: ArrayOps, keys: Array) -> None:
        self._ops = ops
        self.replace_all(keys)

    def replace_all(self, keys: Array) -> None:
        """Makes the sorted ``keys`` the content."""
        self._set(self._ops.fenced(keys), len(keys))

    def _set(self, fenced: tuple[Array, Array | None], size: int) -> None:
        self._fenced = fenced
        self.keys = fenced[0][:size]

    def __len__(self) -> int:
        return len(self.keys)

    @property
    def pending(self) -> int:
        return 0

    def keys_at(self, positions: Array) -> Array:
        """The keys at (valid) ``positions``."""
        return self.keys[positions]

    def rank(self, keys: Array) -> Array:
        """How many keys are smaller than each of the sorted ``keys``."""
        return self._ops.search_fenced(self._fenced, keys)

    def replace(self, removed: Array, inserted: Array, inserted_position: Array) -> None:
        """Removes the keys at sorted ``removed`` positions, inserts ``inserted`` at their final positions.

        One O(S) pass, no sort: the kept keys keep their order and the new ones go where told.
        """
        ops = self._ops
        kept = self.keys
        if len(removed):
            alive = ops.ones_bool(len(kept))
            alive[removed] = False
            kept = kept[alive]
        size = len(kept) + len(inserted)
        padded = ops.padded(size)
        is_kept = ops.ones_bool(size)
        is_kept[inserted_position] = False
        merged = padded[:size]
        merged[inserted_position] = inserted
        merged[is_kept] = kept
        self._set(ops.fence(padded), size)

    def merge(self) -> None:
        """Nothing is pending at the base."""


class _PatchLevel:
    """The keys of the level below minus ``dead`` plus ``delta``, with ``delta``'s positions here.

    Args:
        lower (_BaseLevel or _PatchLevel): the level this patch applies to.
        threshold (int): merged into ``lower`` once ``len(dead) + len(delta)`` exceeds it.
    """

    def __init__(self, ops: ArrayOps, lower: _BaseLevel | _PatchLevel, threshold: int) -> None:
        self._ops = ops
        self.lower = lower
        self.threshold = threshold
        self.reset()

    def reset(self) -> None:
        ops = self._ops
        self.dead = ops.empty()  # sorted positions in ``lower`` of the removed keys
        self.delta = ops.empty()  # sorted inserted keys
        self.delta_live = ops.empty()  # their positions in this level, sorted too
        self._lower_before_dead: Array | None = None

    def __len__(self) -> int:
        return len(self.lower) - len(self.dead) + len(self.delta)

    @property
    def own_pending(self) -> int:
        return len(self.dead) + len(self.delta)

    @property
    def pending(self) -> int:
        return self.own_pending + self.lower.pending

    def _dead_minus_rank(self) -> Array:
        """``dead[i] - i``: a lower position p skips the dead keys whose entry is <= p."""
        if self._lower_before_dead is None:
            self._lower_before_dead = self.dead - self._ops.arange(len(self.dead))
        return self._lower_before_dead

    def locate(self, positions: Array) -> tuple[Array | None, Array | None, Array]:
        """For each position: how many delta keys come before it, the nearest delta key at or after
        it (``None``, ``None`` without delta keys; it is a delta key if its position matches), and
        its lower position (meaningless for a delta key)."""
        ops = self._ops
        lower_position, delta_before, nearest = positions, None, None
        if len(self.delta_live):
            delta_before = ops.search(self.delta_live, positions)
            nearest = delta_before.clip(max=len(self.delta_live) - 1)
            lower_position = positions - delta_before
        if len(self.dead):
            lower_position = lower_position + ops.search(self._dead_minus_rank(), lower_position, right=True)
        return delta_before, nearest, lower_position

    def keys_at(self, positions: Array) -> Array:
        """The keys at (valid) ``positions``."""
        _, nearest, lower_position = self.locate(positions)
        if nearest is None:
            return self.lower.keys_at(lower_position)
        if not len(self.lower):
            return self.delta[nearest]
        hit = self.delta_live[nearest] == positions
        from_lower = self.lower.keys_at(lower_position.clip(0, len(self.lower) - 1))
        return self._ops.where(hit, self.delta[nearest], from_lower)

    def _lower_rank(self, keys: Array) -> Array:
        """How many keys of the level below, minus the dead ones, are smaller than each sorted key."""
        lower_rank = self.lower.rank(keys)
        if not len(self.dead):
            return lower_rank
        return lower_rank - self._ops.search(self.dead, lower_rank)

    def rank(self, keys: Array) -> Array:
        """How many keys are smaller than each of the sorted ``keys``."""
        rank = self._lower_rank(keys)
        if len(self.delta):
            rank = rank + self._ops.search(self.delta, keys)
        return rank

    def replace(self, removed: Array, inserted: Array, inserted_position: Array | None = None) -> None:
        """Removes the keys at sorted ``removed`` positions and inserts the sorted absent ``inserted``.

        ``inserted_position`` (their positions once replaced) is found by search when not given.
        """
        if len(removed):
            removed_before = self._remove(removed)
            # The kept delta keys move down by the removed positions before them.
            self.delta_live = self.delta_live - removed_before
        if len(inserted):
            self._insert(inserted, inserted_position)
        self._lower_before_dead = None
        if self.own_pending > self.threshold:
            self.merge()

    def _remove(self, removed: Array) -> Array:
        """Removes the keys at ``removed``; returns, per kept delta key, the removed positions before it."""
        ops = self._ops
        count = len(self.delta)
        delta_before, nearest, lower_position = self.locate(removed)
        if nearest is not None:
            removed_before = ops.count_at_most(delta_before, count)
            hit = self.delta_live[nearest] == removed
            if ops.any(hit):
                is_kept = ops.ones_bool(count)
                is_kept[nearest[hit]] = False
                self.delta, self.delta_live = self.delta[is_kept], self.delta_live[is_kept]
                removed_before = removed_before[is_kept]
                lower_position = lower_position[~hit]
        else:
            removed_before = ops.empty()
        if len(lower_position):
            self.dead = ops.merge(self.dead, lower_position)
        return removed_before

    def _insert(self, inserted: Array, inserted_position: Array | None) -> None:
        ops = self._ops
        count = len(inserted)
        delta_before = ops.search(self.delta, inserted)
        if inserted_position is None:
            inserted_position = self._lower_rank(inserted) + delta_before + ops.arange(count)
        delta_live = self.delta_live
        if len(self.delta):
            # The kept delta keys move up by the inserted keys before them.
            delta_live = delta_live + ops.count_at_most(delta_before, len(self.delta))
        at = delta_before + ops.arange(count)
        is_kept = ops.ones_bool(len(self.delta) + count)
        is_kept[at] = False
        self.delta = _place(ops, self.delta, inserted, at, is_kept)
        self.delta_live = _place(ops, delta_live, inserted_position, at, is_kept)

    def merge(self) -> None:
        """Folds this patch into the level below."""
        if self.own_pending:
            self.lower.replace(self.dead, self.delta, self.delta_live)
            self.reset()

    def merge_all(self) -> None:
        """Folds this patch and every one below it into the base."""
        self.merge()
        if isinstance(self.lower, _PatchLevel):
            self.lower.merge_all()


class RankIndex:
    """A sorted set of unique int64 keys with batched replacement and order-statistic lookup.

    Args:
        merge_threshold (int): how many pending insertions plus removals are kept aside (in all
            patch levels) before they are merged into the base array (an O(S) pass). Larger values
            make merges rarer and the rewrite of the lower patch slightly slower.
        device (torch.device or str, optional): where the arrays live. Defaults to CPU.
        top_threshold (int, optional): with a value below ``merge_threshold``, a second, small
            patch over the first: every call rewrites only it, and it is merged into the first once
            it holds more than ``top_threshold`` keys. Defaults to ``None``: one patch (at S = 1e6
            and batches of 1024 the second patch's extra binary searches per call cost more than
            the smaller rewrites save, measured).

    Examples:
        >>> index = RankIndex(merge_threshold=4)
        >>> index.rebuild(torch.tensor([30, 10, 20]))
        >>> index.replace(torch.tensor([20]), torch.tensor([40, 5]))
        >>> index.keys_at(torch.arange(len(index)))
        tensor([ 5, 10, 30, 40])
    """

    def __init__(
        self,
        merge_threshold: int,
        device: torch.device | str | None = None,
        top_threshold: int | None = None,
    ) -> None:
        if merge_threshold < 1:
            raise ValueError(f"merge_threshold must be >= 1, got merge_threshold={merge_threshold}")
        if top_threshold is None:
            top_threshold = merge_threshold
        if top_threshold < 1:
            raise ValueError(f"top_threshold must be >= 1, got top_threshold={top_threshold}")
        self.merge_threshold = int(merge_threshold)
        self.top_threshold = int(top_threshold)
        self._device = torch.device("cpu") if device is None else torch.device(device)
        self._build(array_ops(self._device).empty())

    def _build(self, sorted_keys: Array) -> None:
        ops = self._ops = array_ops(self._device)
        self._base = _BaseLevel(ops, sorted_keys)
        if self.top_threshold < self.merge_threshold:
            middle = _PatchLevel(ops, self._base, self.merge_threshold - self.top_threshold)
            self._top = _PatchLevel(ops, middle, self.top_threshold)
        else:
            self._top = _PatchLevel(ops, self._base, self.merge_threshold)
        # Positions and keys of the last remembered lookup, sorted: a replay loop usually updates the
        # keys it just sampled, and positions stay valid until the next replacement.
        self._recent: tuple[Array, Array] | None = None

    @property
    def device(self) -> torch.device:
        """The device of the key arrays."""
        return self._device

    def to(self, device: torch.device | str) -> RankIndex:
        """Moves the arrays to ``device`` (in place) and returns ``self``."""
        keys = self.keys()
        self._device = torch.device(device)
        self._build(array_ops(self._device).array(keys.to(self._device)))
        return self

    def __len__(self) -> int:
        return len(self._top)

    @property
    def pending(self) -> int:
        """Insertions plus removals not yet merged into the base array."""
        return self._top.pending

    def rebuild(self, keys: torch.Tensor) -> None:
        """Replaces the content by ``keys`` (unique, any order) with one sort."""
        ops = self._ops
        self._build(ops.sort(ops.array(keys)))

    def keys(self) -> torch.Tensor:
        """All keys, ascending."""
        self.merge()
        return self._ops.tensor(self._base.keys)

    def merge(self) -> None:
        """Folds every pending insertion and removal into the base array (O(S), no sort)."""
        self._top.merge_all()
        self._recent = None

    def replace(self, removed: torch.Tensor | Array, inserted: torch.Tensor | Array) -> None:
        """Removes the present keys ``removed`` and inserts the absent keys ``inserted``.

        Both may be torch tensors or arrays of this index's backend (:func:`array_ops`).
        """
        ops = self._ops
        removed = ops.sort(ops.array(removed)) if len(removed) else ops.empty()
        inserted = ops.sort(ops.array(inserted)) if len(inserted) else ops.empty()
        removed_position = self._positions(removed) if len(removed) else removed
        self._recent = None
        self._top.replace(removed_position, inserted)
        if self.pending > self.merge_threshold:
            self._top.merge_all()

    def _positions(self, keys: Array) -> Array:
        """Positions of the sorted present ``keys``, from the last remembered lookup where possible."""
        ops = self._ops
        if self._recent is None:
            return self._top.rank(keys)
        recent_position, recent_keys = self._recent
        nearest = ops.search(recent_keys, keys).clip(max=len(recent_keys) - 1)
        position = recent_position[nearest]
        found = recent_keys[nearest] == keys
        if not ops.all(found):
            missing = ~found
            position[missing] = self._top.rank(keys[missing])
        return position

    def keys_at(self, positions: torch.Tensor, remember: bool = False) -> torch.Tensor:
        """The keys at ``positions`` (0 = the smallest key) of the live set.

        Sorted (ascending or descending) ``positions`` are the fast case. With ``remember=True``
        the positions are kept to speed up removing these keys next.
        """
        return self._ops.tensor(self.lookup(self._ops.array(positions), remember))

    def lookup(self, positions: Array, remember: bool = False) -> Array:
        """:meth:`keys_at` on arrays of this index's backend (:func:`array_ops`)."""
        keys = self._top.keys_at(positions)
        if remember and len(positions):
            # Positions are monotone in the key: sorting both keeps them paired.
            self._recent = (self._ops.sort(positions), self._ops.sort(keys))
        return keys

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(size={len(self)}, pending={self.pending}, "
            f"merge_threshold={self.merge_threshold})"
        )
