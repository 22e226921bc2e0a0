"""The rank-based sampling law of prioritized replay, in one object: P(rank k) ∝ k^-α.

Schaul et al. (2016) and the paper (eq. (8)-(10)) draw transition k with probability

    P(k) = (1 / rank(k))^α / Σ_j (1 / rank(j))^α,      j = 1..S,

where S is the number of filled slots and rank 1 is the largest priority, and weigh its loss by the importance
weight ω_k = (S·P(k))^-β over the largest weight (eq. (11)). :class:`PowerLawRanks` owns all of it: the rank weight
``k^-α`` (:meth:`~PowerLawRanks.rank_weights`, the one place the law is written), its CDF (the cumulative sum,
cached once for every filled size), the exact inverse of that CDF, and ω computed from P(k).
"""
from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
import torch

from flock_torchrl.replay import _compiled

__all__ = ["PowerLawRanks"]

NORMALIZATIONS = ("batch", "global")  # the references of the importance weights
ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


class PowerLawRanks:
    """The discrete power law over ranks ``1..S``, with a CDF cache shared by all sizes ``S``.

    Sampling inverts the exact CDF with one stratified uniform per draw: ``u_i = (i + U_i) W(S) / K`` goes to the
    rank ``#{k : W(k) <= u_i}``, then the batch is shuffled. Unlike the classic "K equal segments" scheme this
    lets several draws of one batch land on the same top rank, as the law says they should at K = 1024. The
    inversion (compiled) binary-searches the first ``exact_head`` ranks of the CDF (they stay in cache) and,
    beyond them, starts from the closed-form Euler-Maclaurin inverse of the power law's CDF,
    ``W(k) ≈ C + (k^(1-α) - 1)/(1-α)`` with ``C`` calibrated on the cached CDF at the head, and walks to the
    answer on the cached CDF itself (a binary search if the walk is long). The result is exactly
    ``searchsorted(cdf, u, right=True)``: the closed form only makes it fast, so a change of
    :meth:`rank_weights` keeps every result exact.

    Args:
        alpha (float): the exponent α >= 0; ``alpha=0`` is the uniform law.
        max_size (int): the largest size ``S`` that will be asked for (the buffer capacity).
        exact_head (int, optional): the top ranks whose draws are binary-searched; beyond them the closed form
            starts the search. Defaults to 4096 (32 KB of CDF).

    Examples:
        >>> law = PowerLawRanks(alpha=0.7, max_size=1_000_000)
        >>> p = law.probabilities(1_000_000)
        >>> round(p[0].item(), 4)  # P(rank 1) at S = 1e6: more than 1/1024
        0.0048
        >>> ranks = law.sample(1_000_000, 1024, generator=torch.Generator().manual_seed(0))
        >>> bool((ranks == 0).sum() >= 1)
        True
        >>> law.importance_weights(torch.tensor([0, 9]), 10, beta=1.0)  # (S·P(k))^-β over the batch's largest
        tensor([0.1995, 1.0000], dtype=torch.float64)
    """

    def __init__(self, alpha: float, max_size: int, exact_head: int = 4096) -> None:
        if isinstance(max_size, bool) or not isinstance(max_size, int) or max_size < 1:
            raise ValueError(f"max_size must be an int >= 1, got max_size={max_size!r}")
        if isinstance(exact_head, bool) or not isinstance(exact_head, int) or exact_head < 2:
            raise ValueError(f"exact_head must be an int >= 2, got exact_head={exact_head!r}")
        self._max_size = max_size
        self._head = exact_head
        self._alpha = self._check_alpha(alpha)
        self._cdf = torch.empty(0, dtype=torch.float64)
        self._cdf_view = self._cdf.numpy()
        self._constant: float | None = None  # of the closed-form inverse, once the CDF reaches beyond the head

    @property
    def alpha(self) -> float:
        """The exponent α; setting it drops the cached CDF."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        value = self._check_alpha(value)
        if value != self._alpha:
            self._alpha = value
            self._cdf = self._cdf[:0]
            self._cdf_view = self._cdf.numpy()
            self._constant = None

    @staticmethod
    def _check_alpha(value: float) -> float:
        value = float(value)
        if not 0.0 <= value < math.inf:
            raise ValueError(f"alpha must be finite and >= 0, got alpha={value}")
        return value

    @property
    def max_size(self) -> int:
        """The largest size the law is asked for."""
        return self._max_size

    # ------------------------------------------------------------------ the law
    def rank_weights(self, ranks: ArrayT) -> ArrayT:
        """The unnormalized law ``k^-α`` of one-based float ``ranks`` (a tensor or a NumPy array).

        The CDF, the probabilities and the importance weights are all computed from it.
        """
        return ranks ** -self._alpha

    def cdf(self, size: int) -> torch.Tensor:
        """The cumulative rank weights ``W(k) = Σ_{r<=k} r^-α`` for ``k = 1..size`` (float64).

        The cache grows geometrically, so filling a buffer one batch at a time costs O(1) amortized per new slot
        rather than one cumulative sum per sample; the CDF of a smaller size is a prefix of it.
        """
        return _compiled.as_tensor(self._cdf_array(size))

    def _cdf_array(self, size: int) -> np.ndarray:
        """:meth:`cdf` as a NumPy view."""
        if isinstance(size, bool) or not isinstance(size, int) or not 0 < size <= self._max_size:
            raise ValueError(f"size must be an int in [1, {self._max_size}], got size={size!r}")
        cached = self._cdf.numel()
        if size > cached:
            new_size = min(self._max_size, max(size, 2 * cached, 1024))
            tail = self.rank_weights(torch.arange(cached + 1, new_size + 1, dtype=torch.float64)).cumsum_(0)
            if cached:
                tail += self._cdf[-1]
            self._cdf = torch.cat([self._cdf, tail])
            self._cdf_view = self._cdf.numpy()
        return self._cdf_view[:size]

    def probability(self, ranks: ArrayT, size: int) -> ArrayT:
        """``P(k)`` of zero-based ``ranks`` (0 = the largest priority) over ``size`` ranks (float64)."""
        total = float(self._cdf_array(size)[-1])
        if isinstance(ranks, torch.Tensor):
            return self.rank_weights(ranks.to(torch.float64) + 1.0) / total
        return self.rank_weights(np.add(ranks, 1.0, dtype=np.float64)) / total

    def probabilities(self, size: int) -> torch.Tensor:
        """``P(rank k)`` for ``k = 1..size`` (float64, sums to one)."""
        return self.probability(torch.arange(size, dtype=torch.float64), size)

    def top_probability(self, size: int) -> float:
        """``P(rank 1)`` over ``size`` filled slots."""
        return 1.0 / float(self._cdf_array(size)[-1])

    def importance_weights(self, ranks: ArrayT, size: int, beta: float, normalize_by: str = "batch") -> ArrayT:
        """The importance weights ``ω = (S·P(k))^-β`` of zero-based ``ranks``, over a reference weight (float64).

        Args:
            ranks (torch.Tensor or np.ndarray): zero-based ranks in ``[0, size)``.
            size (int): the number S of ranked slots.
            beta (float): the exponent β.
            normalize_by (str, optional): the reference: ``"batch"``, the largest weight of ``ranks`` (the paper);
                ``"global"``, the weight of the lowest rank S (the largest there is). Defaults to ``"batch"``.

        Returns:
            The weights, as a tensor or an array like ``ranks``; at most 1.
        """
        if normalize_by not in NORMALIZATIONS:
            raise ValueError(f"normalize_by must be one of {NORMALIZATIONS}, got normalize_by={normalize_by!r}")
        weights = (size * self.probability(ranks, size)) ** -float(beta)
        if normalize_by == "global":
            reference = (size * self.probability(size - 1, size)) ** -float(beta)
        else:
            reference = weights.max()
        return weights / reference

    # ------------------------------------------------------------------ sampling
    def sample(self, size: int, batch_size: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draws ``batch_size`` zero-based ranks (0 = the largest priority) from the law over ``size``, shuffled
        so that the position of a draw in the batch says nothing about its rank."""
        ranks, order = self.draw(size, batch_size, generator)
        return _compiled.as_tensor(ranks[order])

    def draw(
        self, size: int, batch_size: int, generator: torch.Generator | None = None, device: torch.device | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The draws of :meth:`sample` in ascending rank order, and the shuffle :meth:`sample` applies (int64).

        The uniforms and the permutation come from torch's RNG: ``generator``, else the default generator of
        ``device`` (CPU by default).
        """
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an int >= 1, got batch_size={batch_size!r}")
        rng_device = generator.device if generator is not None else (device or "cpu")
        uniform = torch.rand(batch_size, dtype=torch.float64, device=rng_device, generator=generator)
        order = torch.randperm(batch_size, device=rng_device, generator=generator)
        cdf = self._cdf_array(size)
        mass = (uniform.cpu().numpy() + np.arange(batch_size, dtype=np.float64)) * (cdf[-1] / batch_size)
        return self._invert(cdf, mass), order.cpu().numpy()

    def invert(self, mass: torch.Tensor, size: int) -> torch.Tensor:
        """Zero-based ranks ``k`` with ``W(k) <= mass < W(k + 1)`` over ``size`` ranks: always
        ``torch.searchsorted(cdf(size), mass, right=True)`` clamped to ``size - 1``."""
        mass = mass.detach().to("cpu", torch.float64).contiguous().numpy()
        return _compiled.as_tensor(self._invert(self._cdf_array(size), mass))

    def _invert(self, cdf: np.ndarray, mass: np.ndarray) -> np.ndarray:
        ranks = np.empty(mass.size, dtype=np.int64)
        _compiled.invert_cdf(cdf, mass, self._head, self._alpha, self._tail_constant(cdf), ranks)
        return ranks

    def _tail_constant(self, cdf: np.ndarray) -> float:
        """``C`` of the closed form, from the cached CDF at the head (0 while the CDF ends in the head)."""
        if cdf.size <= self._head:
            return 0.0
        if self._constant is None:
            head, alpha = float(self._head), self._alpha
            one_minus = 1.0 - alpha
            log_head = math.log(head)
            integral = log_head if abs(one_minus) < 1e-12 else math.expm1(log_head * one_minus) / one_minus
            # Euler-Maclaurin: W(k) ≈ C + F(k) + k^-α/2 - α k^(-α-1)/12, exact to O(k^(-α-3)).
            approx = integral + math.exp(-alpha * log_head) * (0.5 - alpha / 12.0 / head)
            self._constant = float(cdf[self._head - 1]) - approx
        return self._constant

    def __repr__(self) -> str:
        return f"{type(self).__name__}(alpha={self._alpha}, max_size={self._max_size})"
