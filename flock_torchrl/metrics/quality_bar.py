"""The quality bar of the shipped PER-MADDPG policies: which of its four criteria a policy's evaluation metrics meet.

The bar, for the shipped PER-MADDPG policies: success ≥ 0.95 (free), ≥ 0.90 (static), ≥ 0.85 (dynamic);
CCBRR ≤ 0.5 pair-steps per episode; CCBRO no higher than the Olfati-Saber controller's on the same episodes;
connectivity ≥ 0.95. Flocks of more than three robots (:meth:`QualityBar.for_flock`) are held to success ≥ 0.90
(free), ≥ 0.85 (static), ≥ 0.80 (dynamic), CCBRR ≤ 1.0 and connectivity ≥ 0.90: more pairs can collide and more
links can break. ``python -m flock_torchrl.analysis.bar_report`` checks it on the test episodes;
``flock-export --select bar`` and the trainer's ``best.pt`` (``train.best_by=bar``) use :meth:`QualityBar.score` to
choose among checkpoints on validation episodes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

__all__ = ["QualityBar"]

_TINY = 1e-9  # a reference CCBRO of 0 (free): any contact is a large miss


def _issue_min_success() -> dict[str, float]:
    return {"free": 0.95, "static": 0.90, "dynamic": 0.85}


PAPER_FLOCK = 3  # the bar's defaults are for the paper's three robots
# N > 3: success and connectivity 0.05 lower (dynamic: ours, by the same step), twice the robot-contact budget
_LARGE_FLOCK = {"min_success": {"free": 0.90, "static": 0.85, "dynamic": 0.80}, "max_ccbrr": 1.0,
                "min_connectivity": 0.90}


@dataclass(frozen=True)
class QualityBar:
    """Thresholds of the bar; the defaults are the bar the shipped policies are held to.

    Examples:
        >>> bar = QualityBar()
        >>> learned = {"success": 0.97, "ccbrr": 0.2, "ccbro": 1.5, "connectivity": 0.99}
        >>> bar.criteria(learned, {"ccbro": 1.0}, "static")
        {'success': True, 'ccbrr': True, 'ccbro': False, 'connectivity': True}
    """

    min_success: Mapping[str, float] = field(default_factory=_issue_min_success)
    max_ccbrr: float = 0.5
    min_connectivity: float = 0.95

    @classmethod
    def for_flock(cls, n_robots: int) -> QualityBar:
        """The bar for a flock of ``n_robots``: the defaults up to three robots, the larger-flock bar above.

        Examples:
            >>> QualityBar.for_flock(3) == QualityBar(), QualityBar.for_flock(6).max_ccbrr
            (True, 1.0)
        """
        return cls() if n_robots <= PAPER_FLOCK else cls(**_LARGE_FLOCK)

    def criteria(self, learned: Mapping[str, float], reference: Mapping[str, float], scenario: str) -> dict[str, bool]:
        """Which criteria ``learned`` meets; ``reference`` is Olfati-Saber's metrics on the same episodes."""
        if scenario not in self.min_success:
            raise ValueError(f"no success threshold for scenario {scenario!r}; known: {sorted(self.min_success)}")
        return {
            "success": learned["success"] >= self.min_success[scenario],
            "ccbrr": learned["ccbrr"] <= self.max_ccbrr,
            "ccbro": learned["ccbro"] <= reference["ccbro"],
            "connectivity": learned["connectivity"] >= self.min_connectivity,
        }

    def score(self, learned: Mapping[str, float], reference: Mapping[str, float], scenario: str
              ) -> tuple[int, float, float]:
        """How well ``learned`` does against the bar, as a tuple that compares larger-is-better: the number of
        criteria met, then minus the :meth:`shortfall` on the others, then the :meth:`margin` to every threshold.

        Unlike the return, the score does not depend on the reward a policy was trained with, so it ranks the
        checkpoints of one run and those of runs with different rewards alike.

        Examples:
            >>> bar = QualityBar()
            >>> reference = {"ccbro": 1.0}
            >>> safe = {"success": 0.99, "ccbrr": 0.2, "ccbro": 0.5, "connectivity": 0.99}
            >>> crowded = {"success": 1.0, "ccbrr": 0.75, "ccbro": 0.5, "connectivity": 1.0}
            >>> bar.score(safe, reference, "static") > bar.score(crowded, reference, "static")
            True
        """
        met = sum(self.criteria(learned, reference, scenario).values())
        return met, -self.shortfall(learned, reference, scenario) + 0.0, self.margin(learned, reference, scenario)

    def shortfall(self, learned: Mapping[str, float], reference: Mapping[str, float], scenario: str) -> float:
        """How far ``learned`` is from the criteria it misses: the sum of each miss relative to its threshold
        (0 when all are met).

        It compares candidates that meet equally many criteria. Unlike the return, it does not depend on the
        reward the candidates were trained with.

        Examples:
            >>> QualityBar().shortfall({"success": 0.95, "ccbrr": 0.75, "ccbro": 1.2, "connectivity": 1.0},
            ...                        {"ccbro": 1.0}, "static")  # CCBRR 50% and CCBRO 20% over
            0.7
        """
        return round(sum(max(miss, 0.0) for miss in self._relative_misses(learned, reference, scenario)), 12)

    def margin(self, learned: Mapping[str, float], reference: Mapping[str, float], scenario: str) -> float:
        """How close ``learned`` comes to failing: the smallest distance of a criterion to its threshold, as a
        fraction of the room that criterion has (negative when one is missed).

        The room of success and connectivity, fractions that cannot exceed 1, is ``1 - threshold``; that of
        CCBRR and CCBRO, counts that cannot go below 0, is the threshold. A connectivity of 0.99 against 0.95
        thus uses 80% of its room, where "4% over the threshold" would always look like the closest call. Among
        candidates that meet every criterion, the one with the largest margin is the least likely to fail one
        on other episodes.

        Examples:
            >>> QualityBar().margin({"success": 0.99, "ccbrr": 0.4, "ccbro": 0.9, "connectivity": 0.99},
            ...                     {"ccbro": 1.0}, "static")  # CCBRO 10% under the controller's is the closest
            0.1
        """
        rooms = (max(1.0 - self.min_success[scenario], _TINY), self.max_ccbrr, max(reference["ccbro"], _TINY),
                 max(1.0 - self.min_connectivity, _TINY))
        misses = self._misses(learned, reference, scenario)
        return round(min(-miss / room for miss, room in zip(misses, rooms)), 12) + 0.0  # no -0.0

    def _misses(
        self, learned: Mapping[str, float], reference: Mapping[str, float], scenario: str
    ) -> tuple[float, float, float, float]:
        """Per criterion, how far ``learned`` is on the wrong side of its threshold (negative: the right side)."""
        self.criteria(learned, reference, scenario)  # names an unknown scenario
        return (
            self.min_success[scenario] - learned["success"],
            learned["ccbrr"] - self.max_ccbrr,
            learned["ccbro"] - reference["ccbro"],
            self.min_connectivity - learned["connectivity"],
        )

    def _relative_misses(
        self, learned: Mapping[str, float], reference: Mapping[str, float], scenario: str
    ) -> tuple[float, ...]:
        """:meth:`_misses`, each relative to its threshold."""
        thresholds = (self.min_success[scenario], self.max_ccbrr, max(reference["ccbro"], _TINY),
                      self.min_connectivity)
        return tuple(miss / threshold for miss, threshold in zip(self._misses(learned, reference, scenario), thresholds))
