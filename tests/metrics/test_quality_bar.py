"""QualityBar: issue 5's thresholds, each criterion on its own."""
from __future__ import annotations

import pytest

from flock_torchrl.metrics import QualityBar

GOOD = {"success": 0.96, "ccbrr": 0.5, "ccbro": 1.0, "connectivity": 0.95}


def test_issue_thresholds_are_inclusive():
    assert QualityBar().criteria(GOOD, {"ccbro": 1.0}, "free") == dict.fromkeys(GOOD, True)


@pytest.mark.parametrize(("key", "value"), [("success", 0.949), ("ccbrr", 0.51), ("ccbro", 1.01),
                                            ("connectivity", 0.949)])
def test_each_criterion_fails_alone(key, value):
    met = QualityBar().criteria({**GOOD, key: value}, {"ccbro": 1.0}, "free")
    assert [k for k, ok in met.items() if not ok] == [key]


def test_success_threshold_depends_on_the_scenario():
    learned = {**GOOD, "success": 0.87}
    assert [QualityBar().criteria(learned, {"ccbro": 1.0}, s)["success"] for s in ("free", "static", "dynamic")] == [
        False, False, True]


def test_unknown_scenario_is_named():
    with pytest.raises(ValueError, match="'maze'"):
        QualityBar().criteria(GOOD, {"ccbro": 1.0}, "maze")
