"""The violation timeline diagnostic runs end to end on a few episodes, and its curves add up to the metrics."""
from __future__ import annotations

import json

import pytest

from flock_torchrl.analysis import violation_timeline


def test_timeline_curves_sum_to_the_episode_metrics(tmp_path):
    from flock_torchrl.evaluation import evaluate_checkpoint

    out = tmp_path / "violations.png"
    assert violation_timeline.main(["shipped=pretrained:static_per_maddpg", "--episodes", "16", "--seed", "5",
                                    "--out", str(out)]) == 0
    curves = json.loads(out.with_suffix(".json").read_text())["curves"]
    assert out.stat().st_size > 0 and set(curves) == {"shipped", "Olfati-Saber"}
    metrics = evaluate_checkpoint("pretrained:static_per_maddpg", 16, 5)
    shipped = curves["shipped"]
    assert sum(shipped["collisions"]) == pytest.approx(metrics["ccbrr"], abs=1e-4)
    assert sum(shipped["obstacle_contacts"]) == pytest.approx(metrics["ccbro"], abs=1e-4)
    assert 1 - sum(shipped["disconnected"]) / 60 == pytest.approx(metrics["connectivity"], abs=1e-4)
    assert all(v >= 0 for v in shipped["wall_impact"])
