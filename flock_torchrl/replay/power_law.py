"""The rank-based sampling law of prioritized replay: P(rank k) ∝ k^-α.

Schaul et al. (2016) and the paper (eq. (8)-(10)) draw transition k with probability

    P(k) = (1 / rank(k))^α / Σ_j (1 / rank(j))^α,      j = 1..S,

where S is the number of filled slots and rank 1 is the largest priority. The law depends only on
S and α, so its cumulative sum is cached once and shared by every filled size: the cumulative sum
of the first S weights *is* the CDF for size S. Sampling inverts that CDF exactly with stratified
uniforms, which (unlike the classic "K equal segments" scheme) lets several draws of one batch land
on the same top rank, as the law says they should at K = 1024.
"""
from __future__ import annotations

import numpy as np
import torch

from flock_torchrl.replay._backend import Array, array_ops

try:
    from flock_torchrl.replay._kernels import tail_invert as _compiled_tail_invert
except ImportError:  # without Numba the NumPy form below serves
    _compiled_tail_invert = None

__all__ = ["PowerLawRanks"]


class PowerLawRanks:
    """The discrete power law over ranks ``1..S`` with a CDF cache shared by all sizes ``S``.

    Args:
        alpha (float): the exponent α >= 0; ``alpha=0`` is the uniform law.
        max_size (int): the largest size ``S`` that will be asked for (the buffer capacity).
        device (torch.device or str, optional): where the CDF cache lives. Defaults to CPU.
        closed_form_above (int, optional): on CPU, sizes above which the CDF is inverted in closed
            form (certified, see :class:`_TailInverse`) instead of by binary search. Below it the
            CDF fits in cache and binary search is faster; above it (8 MB of CDF at 1e6) the cache
            misses of a binary search cost ~2.5x the closed form. Defaults to 2**18.
        exact_head (int, optional): the top ranks that the closed form leaves to a binary search
            over their (cache-resident) part of the CDF. Defaults to 4096.

    Examples:
        >>> law = PowerLawRanks(alpha=0.7, max_size=1_000_000)
        >>> p = law.probabilities(1_000_000)
        >>> round(p[0].item(), 4)  # P(rank 1) at S = 1e6: more than 1/1024
        0.0048
        >>> ranks = law.sample(1_000_000, 1024, generator=torch.Generator().manual_seed(0))
        >>> bool((ranks == 0).sum() >= 1)
        True
    """

    def __init__(
        self,
        alpha: float,
        max_size: int,
        device: torch.device | str | None = None,
        closed_form_above: int = 2**18,
        exact_head: int = 4096,
    ) -> None:
        if not 0.0 <= float(alpha) < float("inf"):
            raise ValueError(f"alpha must be finite and >= 0, got alpha={alpha}")
        if max_size < 1:
            raise ValueError(f"max_size must be >= 1, got max_size={max_size}")
        if exact_head < 2:
            raise ValueError(f"exact_head must be >= 2, got exact_head={exact_head}")
        self._alpha = float(alpha)
        self._closed_form_above = int(closed_form_above)
        self._exact_head = int(exact_head)
        self._tail: _TailInverse | None = None
        self._max_size = int(max_size)
        self._device = torch.device("cpu") if device is None else torch.device(device)
        self._ops = array_ops(self._device)
        self._cdf = torch.empty(0, dtype=torch.float64, device=self._device)

    @property
    def alpha(self) -> float:
        """The exponent α; setting it drops the cached CDF."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        value = float(value)
        if not 0.0 <= value < float("inf"):
            raise ValueError(f"alpha must be finite and >= 0, got alpha={value}")
        if value != self._alpha:
            self._alpha = value
            self._cdf = self._cdf[:0]
            self._tail = None

    @property
    def device(self) -> torch.device:
        """The device of the CDF cache and of the sampled ranks."""
        return self._device

    def to(self, device: torch.device | str) -> PowerLawRanks:
        """Moves the CDF cache to ``device`` (in place) and returns ``self``."""
        self._device = torch.device(device)
        self._ops = array_ops(self._device)
        self._cdf = self._cdf.to(self._device)
        self._tail = self._fit_tail()
        return self

    def cdf(self, size: int) -> torch.Tensor:
        """The cumulative rank weights ``W(k) = Σ_{r<=k} r^-α`` for ``k = 1..size`` (float64).

        The cache grows geometrically, so filling a buffer one batch at a time costs O(1)
        amortized per new slot rather than one cumulative sum per sample.
        """
        if not 0 < size <= self._max_size:
            raise ValueError(f"size must be in [1, {self._max_size}], got size={size}")
        cached = self._cdf.numel()
        if size > cached:
            new_size = min(self._max_size, max(size, 2 * cached, 1024))
            ranks = torch.arange(
                cached + 1, new_size + 1, dtype=torch.float64, device=self._device
            )
            tail = ranks.pow_(-self._alpha).cumsum_(0)
            if cached:
                tail += self._cdf[-1]
            self._cdf = torch.cat([self._cdf, tail])
            self._tail = self._fit_tail()
        return self._cdf[:size]

    def _fit_tail(self) -> _TailInverse | None:
        if not self._ops.is_numpy or self._cdf.numel() <= self._closed_form_above:
            return None
        return _TailInverse.fit(self._cdf.numpy(), self._alpha, self._exact_head)

    def probabilities(self, size: int) -> torch.Tensor:
        """``P(rank k)`` for ``k = 1..size`` (float64, sums to one)."""
        cdf = self.cdf(size)
        weights = torch.diff(cdf, prepend=cdf.new_zeros(1))
        return weights / cdf[-1]

    def sample(
        self, size: int, batch_size: int, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Draws ``batch_size`` zero-based ranks (0 = the largest priority) from the law over ``size``.

        One uniform per stratum ``[i/K, (i+1)/K)`` of the total mass is pushed through the exact
        inverse CDF, then the batch is shuffled so that the position of a draw in the batch says
        nothing about its rank.
        """
        ranks, order = self.draw(size, batch_size, generator)
        return self._ops.tensor(ranks[order])

    def draw(
        self, size: int, batch_size: int, generator: torch.Generator | None = None
    ) -> tuple[Array, Array]:
        """The draws of :meth:`sample` in ascending rank order, and the shuffle :meth:`sample` applies.

        Both are arrays of :func:`~flock_torchrl.replay._backend.array_ops` (NumPy on CPU).
        """
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got batch_size={batch_size}")
        ops = self._ops
        cdf = ops.view(self.cdf(size))
        uniform, order = ops.uniforms(batch_size, generator)
        mass = (uniform + ops.arange_float(batch_size)) * (cdf[-1] / batch_size)  # ascending
        return self._invert(cdf, mass, size), order

    def invert(self, mass: torch.Tensor, size: int) -> torch.Tensor:
        """Zero-based ranks ``k`` with ``W(k) <= mass < W(k + 1)`` over ``size`` ranks.

        Always equal to ``torch.searchsorted(cdf(size), mass, right=True)`` clamped to
        ``size - 1``. On CPU NumPy runs the search (it narrows each search with the previous answer
        when the queries are sorted, as stratified masses are), or, for sizes above
        ``closed_form_above``, the certified closed-form inverse.
        """
        ops = self._ops
        mass = mass.to(self._device, torch.float64).contiguous()
        return ops.tensor(self._invert(ops.view(self.cdf(size)), ops.view(mass), size))

    def _invert(self, cdf: Array, mass: Array, size: int) -> Array:
        if self._tail is not None and size > self._closed_form_above:
            return self._tail.invert(cdf, mass, size)
        return self._ops.search(cdf, mass, right=True).clip(max=size - 1)

    def importance_weights(
        self,
        ranks: torch.Tensor,
        size: int,
        beta: float,
        normalize_by: str = "batch",
    ) -> torch.Tensor:
        """The importance weights ``ω = (S·P(k))^-β`` of zero-based ``ranks``, normalized to max 1.

        Because ``S·P(k) ∝ rank^-α``, the normalized weight is ``(rank / rank_ref)^(αβ)`` where
        ``rank_ref`` is the lowest rank of the batch (``normalize_by="batch"``) or ``S``, the lowest
        rank of all (``normalize_by="global"``). The weights are exactly ``(S·P(k))^-β`` divided by
        the same reference weight.
        """
        weights = self.weights(self._ops.array(ranks), size, beta, normalize_by)
        return self._ops.tensor(weights)

    def weights(
        self, ranks: Array, size: int, beta: float, normalize_by: str = "batch", ranks_sorted: bool = False
    ) -> Array:
        """:meth:`importance_weights` on backend arrays (float64); ``ranks_sorted`` skips a max."""
        if normalize_by not in ("batch", "global"):
            raise ValueError(
                f"normalize_by must be 'batch' or 'global', got normalize_by={normalize_by!r}"
            )
        exponent = self._alpha * float(beta)
        if exponent == 0.0:
            return self._ops.ones_float64(len(ranks))
        one_based = self._ops.as_float64(ranks) + 1.0
        if normalize_by == "global":
            reference = float(size)
        else:
            reference = one_based[-1] if ranks_sorted else one_based.max()
        return (one_based / reference) ** exponent

    def top_probability(self, size: int) -> float:
        """``P(rank 1)`` over ``size`` filled slots."""
        return 1.0 / self.cdf(size)[-1].item()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(alpha={self._alpha}, max_size={self._max_size})"


_ABOVE_MINUS_ONE = np.nextafter(-1.0, 0.0)


class _TailInverse:
    """Closed-form inverse of ``W(k) = Σ_{r<=k} r^-α`` for the ranks beyond the exact head (NumPy).

    Euler-Maclaurin gives ``W(k) ≈ A(k) = C + F(k) + k^-α/2 - α k^(-α-1)/12`` with
    ``F(k) = (k^(1-α) - 1)/(1-α)`` (``log k`` at α = 1), exact to O(k^(-α-3)) for k >= ``head``.
    ``C`` is calibrated on the cached CDF at ``head`` and ``tolerance`` bounds ``|A(k) - W(k)|``
    over every cached k (times 4, plus rounding), so a candidate ``j`` with
    ``A(j) + tol <= mass < A(j + 1) - tol`` provably is the binary-search answer. Draws in the head,
    or that the check cannot settle (rare for α <= 1; most draws are in the head for large α), are
    binary-searched, so the result is always exactly the binary search's.
    """

    def __init__(self, alpha: float, head: int) -> None:
        self.alpha = alpha
        self.head = head
        self.constant = 0.0
        self.tolerance = 0.0

    def _log_rank(self, excess: np.ndarray) -> np.ndarray:
        """``log F^-1(excess)``: the log-rank whose integral term equals ``excess``."""
        one_minus = 1.0 - self.alpha
        if abs(one_minus) < 1e-12:
            return excess
        argument = excess * one_minus
        if one_minus < 0:  # α > 1: F is bounded; rounding may reach its bound (then: unsettled)
            np.maximum(argument, _ABOVE_MINUS_ONE, out=argument)
        return np.log1p(argument) / one_minus

    def approx(self, rank: np.ndarray) -> np.ndarray:
        """``A(rank)``: the Euler-Maclaurin approximation of ``W(rank)``."""
        one_minus = 1.0 - self.alpha
        log_rank = np.log(rank)
        weight = np.exp(log_rank * -self.alpha)
        if abs(one_minus) < 1e-12:
            integral = log_rank
        else:
            integral = np.expm1(log_rank * one_minus) / one_minus
        return integral + weight * (0.5 - (self.alpha / 12.0) / rank) + self.constant

    @classmethod
    def fit(cls, cdf: np.ndarray, alpha: float, head: int) -> _TailInverse | None:
        """Calibrates on the cached ``cdf``; ``None`` if it does not reach beyond the head."""
        if cdf.size <= head:
            return None
        fitted = cls(alpha, head)
        approx = fitted.approx(np.arange(head, cdf.size + 1, dtype=np.float64))
        fitted.constant = float(cdf[head - 1] - approx[0])
        error = float(np.abs(approx + fitted.constant - cdf[head - 1 :]).max())
        fitted.tolerance = 4.0 * error + 16.0 * np.finfo(np.float64).eps * float(cdf[-1])
        return fitted

    def candidates(self, cdf: np.ndarray, mass: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Candidate ranks for ``mass`` and whether each one is certainly the binary-search answer."""
        head = np.searchsorted(cdf[: self.head], mass, side="right")
        in_head = head < self.head
        # Head draws get the tail formula at the head's edge: finite, then discarded.
        deep = np.maximum(mass, cdf[self.head - 1])
        excess = deep - self.constant
        log_rank = self._log_rank(excess)
        # One fixed-point correction for the k^-α/2 term leaves |k - k*| ~ α/(4k) << 1.
        log_rank = self._log_rank(excess - 0.5 * np.exp(log_rank * -self.alpha))
        candidate = np.floor(np.minimum(np.exp(log_rank), float(size)))
        bounds = self.approx(np.concatenate([candidate, candidate + 1.0]))
        lower, upper = bounds[: candidate.size], bounds[candidate.size :]
        certain = (lower + self.tolerance <= mass) & (mass < upper - self.tolerance) & (candidate < size)
        ranks = np.where(in_head, head, candidate.astype(np.int64))
        return ranks, in_head | certain

    def invert(self, cdf: np.ndarray, mass: np.ndarray, size: int) -> np.ndarray:
        """``searchsorted(cdf[:size], mass, side="right")`` clamped to ``size - 1``."""
        if _compiled_tail_invert is not None:
            ranks = np.empty(mass.size, dtype=np.int64)
            _compiled_tail_invert(
                cdf, np.ascontiguousarray(mass, dtype=np.float64), size, self.head, self.alpha,
                self.constant, _ABOVE_MINUS_ONE, ranks,
            )  # fmt: skip
            return ranks
        ranks, settled = self.candidates(cdf, mass, size)
        if not settled.all():
            unsettled = ~settled
            ranks[unsettled] = np.searchsorted(cdf[:size], mass[unsettled], side="right")
        return np.minimum(ranks, size - 1, out=ranks)
