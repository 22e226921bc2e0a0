"""A sorted set of (priority, slot) keys that answers "which slot holds rank r?" in O(log S).

Rank-based replay needs, at sampling time, the storage slot at a given rank of the current
priorities. Re-sorting all S priorities after every update costs O(S log S) (about 0.1 s for
S = 1e6 on one core with torch), so the ranking is kept as a two-level sorted structure instead:

* ``base``: one sorted array of keys, rebuilt rarely. Keys removed since the rebuild stay in it
  and are listed in ``dead`` (their sorted positions), so removing costs O(B log S), not O(S).
* ``delta``: a small sorted array of the keys inserted since the rebuild.

The i-th smallest live key is found from the sorted positions of the dead keys and of the delta
keys with a few binary searches per query. When ``delta`` plus ``dead`` outgrow
``merge_threshold`` keys, both are merged into a new ``base`` in O(S) (no sort). Each key packs
the float32 bit pattern of a non-negative priority (monotone in the value) into the high 32 bits
and the slot into the low 32 bits, so keys are unique and order by priority, ties by slot.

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
        self._base = self._ops.empty()
        self._reset_pending()

    @property
    def device(self) -> torch.device:
        """The device of the key arrays."""
        return self._device

    def to(self, device: torch.device | str) -> RankIndex:
        """Moves the arrays to ``device`` (in place) and returns ``self``."""
        keys = self.keys()
        self._device = torch.device(device)
        self._ops = array_ops(self._device)
        self._base = self._ops.array(keys.to(self._device))
        self._reset_pending()
        return self

    def __len__(self) -> int:
        return len(self._base) - len(self._dead) + len(self._delta)

    @property
    def pending(self) -> int:
        """Insertions plus removals not yet merged into the base array."""
        return len(self._dead) + len(self._delta)

    def rebuild(self, keys: torch.Tensor) -> None:
        """Replaces the content by ``keys`` (unique, any order) with one sort."""
        self._base = self._ops.sort(self._ops.array(keys))
        self._reset_pending()

    def _reset_pending(self) -> None:
        ops = self._ops
        self._dead = ops.empty()  # sorted positions in base of the removed keys
        self._delta = ops.empty()  # sorted inserted keys
        self._delta_base_position = ops.empty()  # searchsorted(base, delta), sorted too
        self._lookup: tuple[Array, Array] | None = None
        # Sorted base positions and keys of the last lookup: a replay loop usually updates the
        # keys it just sampled, and base positions only change at a merge or rebuild.
        self._recent: tuple[Array, Array] | None = None

    def keys(self) -> torch.Tensor:
        """All keys, ascending."""
        self.merge()
        return self._ops.tensor(self._base)

    def replace(self, removed: torch.Tensor | Array, inserted: torch.Tensor | Array) -> None:
        """Removes the present keys ``removed`` and inserts the absent keys ``inserted``.

        Both may be torch tensors or arrays of this index's backend (:func:`array_ops`).
        """
        ops = self._ops
        if len(removed):
            self._remove(ops.sort(ops.array(removed)))
        if len(inserted):
            self._add(ops.sort(ops.array(inserted)))
        self._lookup = None
        if self.pending > self.merge_threshold:
            self.merge()

    def _remove(self, keys: Array) -> None:
        ops = self._ops
        in_base = keys
        if len(self._delta):
            position = ops.search(self._delta, keys).clip(max=len(self._delta) - 1)
            in_delta = self._delta[position] == keys
            in_base = keys[~in_delta]
            delta_position = position[in_delta]
            self._delta = ops.delete(self._delta, delta_position)
            self._delta_base_position = ops.delete(self._delta_base_position, delta_position)
        if len(in_base):
            self._dead = ops.merge(self._dead, self._base_positions(in_base))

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

    def _add(self, keys: Array) -> None:
        # Positions in ``base`` are monotone in the key, so the two arrays merge independently.
        ops = self._ops
        self._delta_base_position = ops.merge(self._delta_base_position, ops.search_large(self._base, keys))
        self._delta = ops.merge(self._delta, keys)

    def _lookup_tables(self) -> tuple[Array, Array]:
        """(live position of every delta key, dead positions minus their own rank)."""
        if self._lookup is None:
            ops = self._ops
            dead_before = ops.count_less(self._dead, self._delta_base_position)
            delta_position = self._delta_base_position - dead_before + ops.arange(len(self._delta))
            self._lookup = (delta_position, self._dead - ops.arange(len(self._dead)))
        return self._lookup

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
        delta_position, live_before_dead = self._lookup_tables()
        base_rank, from_delta, hit = positions, None, None
        if len(delta_position):
            delta_before = ops.search(delta_position, positions)
            nearest = delta_before.clip(max=len(delta_position) - 1)
            hit = delta_position[nearest] == positions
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
        delta_position, _ = self._lookup_tables()
        live = ops.ones_bool(len(self._base))
        live[self._dead] = False
        from_base = ops.ones_bool(len(self))
        from_base[delta_position] = False
        merged = ops.uninitialized(len(self))
        merged[delta_position] = self._delta
        merged[from_base] = self._base[live]
        self._base = merged
        self._reset_pending()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(size={len(self)}, pending={self.pending}, "
            f"merge_threshold={self.merge_threshold})"
        )
