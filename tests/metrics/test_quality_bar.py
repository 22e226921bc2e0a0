"""QualityBar: the shipped policies' thresholds, each criterion on its own."""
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


def test_shortfall_is_zero_when_every_criterion_is_met():
    assert QualityBar().shortfall(GOOD, {"ccbro": 1.0}, "free") == 0.0


def test_shortfall_adds_each_miss_relative_to_its_threshold():
    learned = {"success": 0.81, "ccbrr": 1.0, "ccbro": 3.0, "connectivity": 0.95}  # 10%, 100%, 50% short
    assert QualityBar().shortfall(learned, {"ccbro": 2.0}, "static") == pytest.approx(0.1 + 1.0 + 0.5)


def test_shortfall_ranks_a_near_miss_above_a_far_one():
    bar, reference = QualityBar(), {"ccbro": 2.26}
    near = {"success": 0.87, "ccbrr": 0.36, "ccbro": 2.74, "connectivity": 0.98}
    far = {"success": 0.94, "ccbrr": 0.35, "ccbro": 4.97, "connectivity": 1.0}
    assert bar.shortfall(near, reference, "dynamic") < bar.shortfall(far, reference, "dynamic")


def test_margin_is_the_closest_criterion_as_a_fraction_of_its_room():
    # success uses 90% of its room (0.09 of 0.1), CCBRR 20% (0.1 of 0.5), CCBRO 20%, connectivity 60% (0.03 of 0.05)
    learned = {"success": 0.99, "ccbrr": 0.4, "ccbro": 0.8, "connectivity": 0.98}
    assert QualityBar().margin(learned, {"ccbro": 1.0}, "static") == pytest.approx(0.2)


def test_margin_is_negative_when_a_criterion_fails():
    learned = {"success": 0.99, "ccbrr": 0.45, "ccbro": 1.3, "connectivity": 0.99}  # CCBRO 30% over
    assert QualityBar().margin(learned, {"ccbro": 1.0}, "static") == pytest.approx(-0.3)


def test_margin_prefers_the_candidate_further_from_every_threshold():
    bar, reference = QualityBar(), {"ccbro": 0.88}
    close = {"success": 0.98, "ccbrr": 0.1, "ccbro": 0.87, "connectivity": 0.999}
    clear = {"success": 0.95, "ccbrr": 0.3, "ccbro": 0.75, "connectivity": 0.99}
    assert bar.shortfall(close, reference, "static") == bar.shortfall(clear, reference, "static") == 0.0
    assert bar.margin(clear, reference, "static") > bar.margin(close, reference, "static")


def test_a_larger_flock_is_held_to_the_larger_flock_bar():
    six = {"success": 0.87, "ccbrr": 0.9, "ccbro": 1.0, "connectivity": 0.92}
    reference = {"ccbro": 1.0}
    assert QualityBar.for_flock(3) == QualityBar() and QualityBar.for_flock(2) == QualityBar()
    assert not any(QualityBar.for_flock(3).criteria(six, reference, "static")[k] for k in ("success", "ccbrr"))
    assert all(QualityBar.for_flock(6).criteria(six, reference, "static").values())
    assert not QualityBar.for_flock(6).criteria(six, reference, "free")["success"]  # free wants 0.90
    assert QualityBar.for_flock(20).min_success == {"free": 0.90, "static": 0.85, "dynamic": 0.80}
