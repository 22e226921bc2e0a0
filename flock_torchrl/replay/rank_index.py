"""A sorted set of (priority, slot) keys that answers "which slot holds rank r?" in O(log S).

Rank-based replay needs, at sampling time, the storage slot at a given rank of the current
priorities. Re-sorting all S priorities after every update costs O(S log S) (about 0.1 s for
S = 1e6 on one core with torch), so the ranking is kept as a sorted base array plus a patch:

* ``base``: one sorted array of keys, rebuilt or merged rarely. Keys removed since then stay in it;
  their sorted positions are listed in ``dead``, so a removal costs O(B log S), not O(S).
* ``delta``: the sorted keys inserted since, each with the number of live base keys below it.

The i-th smallest live key is found with two binary searches into the small patch arrays per query.
An update rewrites the patch arrays (O(pending) memory passes, no sort) and one binary search per
inserted key into the base. When the patch outgrows ``merge_threshold`` keys it is merged into a
new ``base`` in O(S), without sorting. Each key packs the float32 bit pattern of a non-negative
priority (monotone in the value) into the high 32 bits and the slot into the low 32 bits, so keys
are unique and order by priority, ties by slot.

On CPU the arrays are NumPy arrays (see :mod:`flock_torchrl.replay._backend`); on other devices the
same code runs on torch tensors.
"""
from __future__ import annotations

import torch

from flock_torchrl.replay._backend import SLOT_BITS, SLOT_MASK, Array, array_ops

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


class RankIndex:
    """A sorted set of unique int64 keys with batched replacement and order-statistic lookup.

    Args:
        merge_threshold (int): how many pending insertions plus removals are kept aside before they
            are merged into the base array (an O(S) pass). Larger values make merges rarer and
            every update and lookup slightly slower.
        device (torch.device or str, optional): where the arrays live. Defaults to CPU.

    Examples:
        >>> index = RankIndex(merge_threshold=4)
        >>> index.rebuild(torch.tensor([30, 10, 20]))
        >>> index.replace(torch.tensor([20]), torch.tensor([40, 5]))
        >>> index.keys_at(torch.arange(len(index)))
        tensor([ 5, 10, 30, 40])
    """

    def __init__(self, merge_threshold: int, device: torch.device | str | None = None) -> None:
        if merge_threshold < 1:
            raise ValueError(f"merge_threshold must be >= 1, got merge_threshold={merge_threshold}")
        self.merge_threshold = int(merge_threshold)
        self._device = torch.device("cpu") if device is None else torch.device(device)
        self._ops = array_ops(self._device)
        self._set_base(self._ops.empty())

    @property
    def device(self) -> torch.device:
        """The device of the key arrays."""
        return self._device

    def to(self, device: torch.device | str) -> RankIndex:
        """Moves the arrays to ``device`` (in place) and returns ``self``."""
        keys = self.keys()
        self._device = torch.device(device)
        self._ops = array_ops(self._device)
        self._set_base(self._ops.array(keys.to(self._device)))
        return self

    def __len__(self) -> int:
        return len(self._base) - len(self._dead) + len(self._delta)

    @property
    def pending(self) -> int:
        """Insertions plus removals not yet merged into the base array."""
        return len(self._dead) + len(self._delta)

    def rebuild(self, keys: torch.Tensor) -> None:
        """Replaces the content by ``keys`` (unique, any order) with one sort."""
        self._set_base(self._ops.sort(self._ops.array(keys)))

    def _set_base(self, base: Array) -> None:
        self._base = base
        self._reset_pending()

    def _reset_pending(self) -> None:
        ops = self._ops
        self._dead = ops.empty()  # sorted positions in base of the removed keys
        self._delta = ops.empty()  # sorted inserted keys
        self._delta_lower = ops.empty()  # live base keys below each delta key (non-decreasing)
        self._tables: tuple[Array, Array] | None = None
        # Sorted base positions and keys of the last remembered lookup: a replay loop usually
        # updates the keys it just sampled, and base positions only change at a merge or rebuild.
        self._recent: tuple[Array, Array] | None = None

    def keys(self) -> torch.Tensor:
        """All keys, ascending."""
        self.merge()
        return self._ops.tensor(self._base)

    # ------------------------------------------------------------------ updates
    def replace(self, removed: torch.Tensor | Array, inserted: torch.Tensor | Array) -> None:
        """Removes the present keys ``removed`` and inserts the absent keys ``inserted``.

        Both may be torch tensors or arrays of this index's backend (:func:`array_ops`).
        """
        ops = self._ops
        removed, inserted = ops.sort(ops.array(removed)), ops.sort(ops.array(inserted))
        if not len(removed) and not len(inserted):
            return
        from_delta = ops.empty()
        if len(removed) and len(self._delta):
            position = ops.search(self._delta, removed).clip(max=len(self._delta) - 1)
            in_delta = self._delta[position] == removed
            from_delta, removed = position[in_delta], removed[~in_delta]
        if len(removed):
            self._remove_from_base(removed)
        self._splice_delta(from_delta, inserted)
        self._tables = None
        if self.pending > self.merge_threshold:
            self.merge()

    def _remove_from_base(self, keys: Array) -> None:
        """Marks the sorted base ``keys`` dead and lowers the counts of the delta keys above them."""
        ops = self._ops
        position = self._base_positions(keys)
        self._dead = ops.insert_sorted(self._dead, ops.search(self._dead, position), position)
        if len(self._delta):
            # Each delta key has one live base key less below it per removed key below it.
            self._delta_lower = self._delta_lower - ops.counts_below(ops.search(self._delta, keys), len(self._delta))

    def _splice_delta(self, dropped: Array, keys: Array) -> None:
        """Deletes the delta entries at positions ``dropped`` and inserts the sorted ``keys``."""
        ops = self._ops
        delta, lower = self._delta, self._delta_lower
        if len(dropped):
            keep = ops.ones_bool(len(delta))
            keep[dropped] = False
            delta, lower = delta[keep], lower[keep]
        if len(keys):
            base_position = ops.search_large(self._base, keys)
            # live base keys below = base keys below - dead base keys below
            new_lower = base_position - ops.search(self._dead, base_position)
            at = ops.search(delta, keys)
            delta = ops.insert_sorted(delta, at, keys)
            lower = ops.insert_sorted(lower, at, new_lower)
        self._delta, self._delta_lower = delta, lower

    def _base_positions(self, keys: Array) -> Array:
        """Positions of the sorted live base ``keys``, from the last lookup where possible."""
        ops = self._ops
        if self._recent is None:
            return ops.search_large(self._base, keys)
        recent_position, recent_keys = self._recent
        nearest = ops.search(recent_keys, keys).clip(max=len(recent_keys) - 1)
        found = recent_keys[nearest] == keys
        position = recent_position[nearest]
        if not ops.all(found):
            missing = ~found
            position[missing] = ops.search_large(self._base, keys[missing])
        return position

    # ------------------------------------------------------------------ lookups
    def _lookup_tables(self) -> tuple[Array, Array]:
        """(live position of every delta key, dead base positions minus their own rank)."""
        if self._tables is None:
            ops = self._ops
            self._tables = (
                self._delta_lower + ops.arange(len(self._delta)),
                self._dead - ops.arange(len(self._dead)),
            )
        return self._tables

    def keys_at(self, positions: torch.Tensor, remember: bool = False) -> torch.Tensor:
        """The keys at ``positions`` (0 = the smallest key) of the live set.

        Sorted (ascending or descending) ``positions`` are the fast case. With ``remember=True``
        the base positions found are kept to speed up removing these keys next.
        """
        return self._ops.tensor(self.lookup(self._ops.array(positions), remember))

    def lookup(self, positions: Array, remember: bool = False) -> Array:
        """:meth:`keys_at` on arrays of this index's backend (:func:`array_ops`)."""
        if not self.pending:
            return self._from_base(positions, remember)
        ops = self._ops
        delta_live, live_before_dead = self._lookup_tables()
        base_rank, from_delta, hit = positions, None, None
        if len(delta_live):
            delta_before = ops.search(delta_live, positions)
            nearest = delta_before.clip(max=len(delta_live) - 1)
            hit = delta_live[nearest] == positions
            from_delta = self._delta[nearest]
            base_rank = positions - delta_before
        if not len(self._base):
            return from_delta
        if len(live_before_dead):
            base_rank = base_rank + ops.search(live_before_dead, base_rank, right=True)
        from_base = self._from_base(base_rank.clip(0, len(self._base) - 1), remember)
        if from_delta is None:
            return from_base
        return ops.where(hit, from_delta, from_base)

    def _from_base(self, base_position: Array, remember: bool) -> Array:
        keys = self._base[base_position]
        if remember and len(base_position):
            # Base positions are monotone in the key: sorting them sorts the keys too.
            position = self._ops.sort(base_position)
            self._recent = (position, self._base[position])
        return keys

    def merge(self) -> None:
        """Folds the pending insertions and removals into the base array (O(S), no sort)."""
        if not self.pending:
            return
        ops = self._ops
        live = ops.ones_bool(len(self._base))
        live[self._dead] = False
        # delta_lower is where each delta key goes among the live base keys.
        self._set_base(ops.insert_sorted(self._base[live], self._delta_lower, self._delta))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(size={len(self)}, pending={self.pending}, "
            f"merge_threshold={self.merge_threshold})"
        )
