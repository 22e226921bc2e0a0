"""Wall-clock accounting of a training loop's phases (env, replay, updates, evaluation, I/O)."""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager
from typing import Iterator


class PhaseTimer:
    """Accumulates seconds per named phase.

    On CUDA the host does not wait for kernels, so a phase's time is what the host spent launching it; pass
    ``synchronize=True`` to wait for the device at the end of each phase (exact, but slower).

    Examples:
        >>> timer = PhaseTimer()
        >>> with timer("env"):
        ...     pass
        >>> sorted(timer.totals)
        ['env']
    """

    def __init__(self, synchronize: bool = False) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self.synchronize = synchronize

    @contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            if self.synchronize:
                import torch

                torch.cuda.synchronize()
            self.totals[phase] += time.perf_counter() - start

    def shares(self) -> dict[str, float]:
        """Fraction of the timed total spent in each phase."""
        total = sum(self.totals.values()) or 1.0
        return {phase: seconds / total for phase, seconds in self.totals.items()}
