"""Array primitives of the replay hot paths: NumPy on CPU, torch on every other device.

The rank index and the rank law run a few dozen small array operations per sampled batch. On CPU
they run on NumPy views of the torch tensors: NumPy's vectorized sort is several times faster than
torch's on one thread, its per-call overhead is about a third of torch's on arrays of ~1e3
elements, and it never starts a thread pool (torch's parallel ``searchsorted`` collapses on a
loaded machine). The torch backend runs the same code on CUDA. Both expose the same methods, and
the calling code only uses syntax the two array types share (indexing, arithmetic, ``clip``).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["Array", "ArrayOps", "array_ops", "padded_keys", "SLOT_BITS", "SLOT_MASK", "FENCE_STRIDE"]

Array = Any  # np.ndarray on CPU, torch.Tensor elsewhere
SLOT_BITS = 32
SLOT_MASK = (1 << SLOT_BITS) - 1
# A fence of every 64th key of 1e6 keys is 125 KB (it stays in cache where the 8 MB array does not),
# and 64 keys are 8 cache lines: a search is a cached one in the fence, then 6 probes in one block.
FENCE_STRIDE = 64
_PAD_KEY = np.iinfo(np.int64).max  # above every key (priorities are finite)

_NUMPY_DTYPES = {torch.float32: np.float32, torch.float64: np.float64}


def padded_keys(size: int) -> np.ndarray:
    """Room for ``size`` keys in whole fence blocks (at least one pad key), padding filled in."""
    padded = np.empty((size // FENCE_STRIDE + 1) * FENCE_STRIDE, dtype=np.int64)
    padded[size:] = _PAD_KEY
    return padded


class _NumpyOps:
    """Array primitives on NumPy (CPU)."""

    is_numpy = True

    def __init__(self, device: torch.device) -> None:
        self.device = device

    @staticmethod
    def array(values: torch.Tensor | np.ndarray) -> np.ndarray:
        """An int64 array of ``values`` (a view when possible)."""
        if isinstance(values, np.ndarray):
            return values.astype(np.int64, copy=False)
        return values.detach().to("cpu", torch.int64).contiguous().numpy()

    @staticmethod
    def view(tensor: torch.Tensor) -> np.ndarray:
        """A NumPy view of a contiguous CPU tensor (writes go through)."""
        return tensor.numpy()

    @staticmethod
    def unique(values: np.ndarray) -> np.ndarray:
        # Sort-based (np.unique hashes integers in NumPy 2, several times slower here).
        ordered = np.sort(values)
        if ordered.size < 2:
            return ordered
        keep = np.empty(ordered.size, dtype=bool)
        keep[0] = True
        np.not_equal(ordered[1:], ordered[:-1], out=keep[1:])
        return ordered[keep]

    @staticmethod
    def make_keys(priorities: np.ndarray, slots: np.ndarray) -> np.ndarray:
        keys = priorities.astype(np.float32, copy=False).view(np.int32).astype(np.int64)
        keys <<= SLOT_BITS
        keys |= slots
        return keys

    @staticmethod
    def tensor(array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array))

    @staticmethod
    def empty() -> np.ndarray:
        return np.empty(0, dtype=np.int64)

    @staticmethod
    def arange(n: int) -> np.ndarray:
        return np.arange(n, dtype=np.int64)

    @staticmethod
    def ones_bool(n: int) -> np.ndarray:
        return np.ones(n, dtype=bool)

    @staticmethod
    def uninitialized(n: int) -> np.ndarray:
        return np.empty(n, dtype=np.int64)

    @staticmethod
    def sort(values: np.ndarray) -> np.ndarray:
        return np.sort(values)

    @staticmethod
    def merge(first: np.ndarray, second: np.ndarray) -> np.ndarray:
        # A stable sort of two sorted runs is a linear merge (timsort).
        return np.sort(np.concatenate([first, second]), kind="stable")

    @staticmethod
    def delete(values: np.ndarray, positions: np.ndarray) -> np.ndarray:
        return np.delete(values, positions)

    @staticmethod
    def search(values: np.ndarray, queries: np.ndarray, right: bool = False) -> np.ndarray:
        return np.searchsorted(values, queries, side="right" if right else "left")

    @staticmethod
    def padded(size: int) -> np.ndarray:
        return padded_keys(size)

    @staticmethod
    def fence(padded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`padded` keys (filled in) and the last key of each block."""
        return padded, padded[FENCE_STRIDE - 1 :: FENCE_STRIDE].copy()

    def fenced(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sorted ``values`` in :meth:`padded` room, and each block's last key."""
        padded = self.padded(values.size)
        padded[: values.size] = values
        return self.fence(padded)

    @staticmethod
    def search_fenced(fenced: tuple[np.ndarray, np.ndarray], queries: np.ndarray) -> np.ndarray:
        """``searchsorted(values, queries)`` (left) on :meth:`fenced` values.

        A binary search of the whole array misses the cache at almost every step for 1e6 keys; the
        fence finds the block (its last key is the first >= the query), then a branch-free binary
        search over the block's first 63 keys finds the position.
        """
        padded, fence = fenced
        position = np.searchsorted(fence, queries) * FENCE_STRIDE
        step = FENCE_STRIDE // 2
        while step:
            position += (padded[position + (step - 1)] < queries) * step
            step //= 2
        return position

    @staticmethod
    def count_at_most(indices: np.ndarray, n: int) -> np.ndarray:
        """For each ``i < n``, how many of ``indices`` (in ``[0, n]``) are ``<= i``."""
        return np.bincount(indices, minlength=n + 1)[:n].cumsum()

    @staticmethod
    def concat(arrays: list[np.ndarray]) -> np.ndarray:
        return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)

    @staticmethod
    def where(condition: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return np.where(condition, first, second)

    @staticmethod
    def uniforms(n: int, generator: torch.Generator | None) -> tuple[np.ndarray, np.ndarray]:
        """``n`` float64 uniforms and a random permutation of ``n``, from torch's RNG."""
        rng_device = generator.device if generator is not None else "cpu"
        uniform = torch.rand(n, dtype=torch.float64, device=rng_device, generator=generator)
        order = torch.randperm(n, device=rng_device, generator=generator)
        return uniform.cpu().numpy(), order.cpu().numpy()

    @staticmethod
    def arange_float(n: int) -> np.ndarray:
        return np.arange(n, dtype=np.float64)

    @staticmethod
    def as_float64(values: np.ndarray) -> np.ndarray:
        return values.astype(np.float64)

    @staticmethod
    def ones_float64(n: int) -> np.ndarray:
        return np.ones(n, dtype=np.float64)

    @staticmethod
    def as_dtype(values: np.ndarray, dtype: torch.dtype) -> np.ndarray:
        return values.astype(_NUMPY_DTYPES[dtype], copy=False)

    @staticmethod
    def all(mask: np.ndarray) -> bool:
        return bool(mask.all())

    @staticmethod
    def any(mask: np.ndarray) -> bool:
        return bool(mask.any())


class _TorchOps:
    """The same primitives on torch tensors (any device)."""

    is_numpy = False

    def __init__(self, device: torch.device) -> None:
        self.device = device

    def array(self, tensor: torch.Tensor) -> torch.Tensor:
        return tensor.detach().to(self.device, torch.int64).contiguous()

    @staticmethod
    def view(tensor: torch.Tensor) -> torch.Tensor:
        return tensor

    @staticmethod
    def unique(values: torch.Tensor) -> torch.Tensor:
        return torch.unique(values)

    @staticmethod
    def make_keys(priorities: torch.Tensor, slots: torch.Tensor) -> torch.Tensor:
        keys = priorities.to(torch.float32).view(torch.int32).to(torch.int64)
        return keys.bitwise_left_shift_(SLOT_BITS).bitwise_or_(slots)

    @staticmethod
    def tensor(array: torch.Tensor) -> torch.Tensor:
        return array

    def empty(self) -> torch.Tensor:
        return torch.empty(0, dtype=torch.int64, device=self.device)

    def arange(self, n: int) -> torch.Tensor:
        return torch.arange(n, device=self.device)

    def ones_bool(self, n: int) -> torch.Tensor:
        return torch.ones(n, dtype=torch.bool, device=self.device)

    def uninitialized(self, n: int) -> torch.Tensor:
        return torch.empty(n, dtype=torch.int64, device=self.device)

    @staticmethod
    def sort(values: torch.Tensor) -> torch.Tensor:
        return torch.sort(values).values

    @staticmethod
    def merge(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        return torch.sort(torch.cat([first, second])).values

    @staticmethod
    def delete(values: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        keep = torch.ones(values.numel(), dtype=torch.bool, device=values.device)
        keep[positions] = False
        return values[keep]

    @staticmethod
    def search(values: torch.Tensor, queries: torch.Tensor, right: bool = False) -> torch.Tensor:
        return torch.searchsorted(values, queries, right=right)

    def padded(self, size: int) -> torch.Tensor:
        return torch.empty(size, dtype=torch.int64, device=self.device)

    @staticmethod
    def fence(padded: torch.Tensor) -> tuple[torch.Tensor, None]:
        # A GPU binary search hides its memory latency across threads: no fence needed.
        return padded, None

    @staticmethod
    def fenced(values: torch.Tensor) -> tuple[torch.Tensor, None]:
        return values, None

    @staticmethod
    def search_fenced(fenced: tuple[torch.Tensor, None], queries: torch.Tensor) -> torch.Tensor:
        return torch.searchsorted(fenced[0], queries)

    @staticmethod
    def count_at_most(indices: torch.Tensor, n: int) -> torch.Tensor:
        return torch.bincount(indices, minlength=n + 1)[:n].cumsum(0)

    @staticmethod
    def concat(arrays: list[torch.Tensor]) -> torch.Tensor:
        return arrays[0] if len(arrays) == 1 else torch.cat(arrays)

    @staticmethod
    def where(condition: torch.Tensor, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        return torch.where(condition, first, second)

    def uniforms(self, n: int, generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` float64 uniforms and a random permutation of ``n``, from torch's RNG."""
        rng_device = generator.device if generator is not None else self.device
        uniform = torch.rand(n, dtype=torch.float64, device=rng_device, generator=generator)
        order = torch.randperm(n, device=rng_device, generator=generator)
        return uniform.to(self.device), order.to(self.device)

    def arange_float(self, n: int) -> torch.Tensor:
        return torch.arange(n, dtype=torch.float64, device=self.device)

    @staticmethod
    def as_float64(values: torch.Tensor) -> torch.Tensor:
        return values.to(torch.float64)

    def ones_float64(self, n: int) -> torch.Tensor:
        return torch.ones(n, dtype=torch.float64, device=self.device)

    @staticmethod
    def as_dtype(values: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        return values.to(dtype)

    @staticmethod
    def all(mask: torch.Tensor) -> bool:
        return bool(mask.all())

    @staticmethod
    def any(mask: torch.Tensor) -> bool:
        return bool(mask.any())


ArrayOps = _NumpyOps | _TorchOps


def array_ops(device: torch.device) -> ArrayOps:
    """The array primitives for ``device``: NumPy on CPU, torch elsewhere."""
    return _NumpyOps(device) if device.type == "cpu" else _TorchOps(device)
