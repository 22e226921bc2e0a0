"""Goodness-of-fit helpers for the replay tests (scipy is not a dependency)."""
from __future__ import annotations

import math

import torch


def chi2_critical(dof: int, alpha: float = 1e-3) -> float:
    """Upper ``alpha`` quantile of the chi-square law with ``dof`` degrees of freedom.

    Wilson-Hilferty: ``(X/k)^(1/3)`` is close to normal with mean ``1 - 2/(9k)`` and variance
    ``2/(9k)``; for k >= 10 the quantile is within 1% of the exact one (e.g. k = 49, alpha = 1e-3:
    85.35 exact, 85.4 here), far below the statistic a wrong law produces with 1e5 draws.
    """
    z = torch.special.ndtri(torch.tensor(1.0 - alpha, dtype=torch.float64)).item()
    spread = 2.0 / (9.0 * dof)
    return dof * (1.0 - spread + z * math.sqrt(spread)) ** 3


def chi2_statistic(observed: torch.Tensor, expected: torch.Tensor) -> float:
    """Pearson's statistic ``Σ (O - E)^2 / E``."""
    observed, expected = observed.to(torch.float64), expected.to(torch.float64)
    return ((observed - expected) ** 2 / expected).sum().item()
