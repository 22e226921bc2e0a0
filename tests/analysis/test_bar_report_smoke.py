"""The quality-bar report checks the shipped policies and, with --sets, repeats on more fresh episode sets."""
from __future__ import annotations

import json

import pytest

from flock_torchrl.analysis import bar_report


def test_bar_and_repeated_sets(tmp_path):
    out = tmp_path / "bar.json"
    assert bar_report.main(["--episodes", "8", "--seed", "3", "--sets", "2", "--sets-seed", "40",
                            "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["results"]) == {"free", "static", "dynamic"}
    for scenario, rep in result["repeated"].items():
        assert rep["seeds"] == [40, 41]
        gaps = [s["learned"]["ccbro"] - s["olfati_saber"]["ccbro"] for s in rep["sets"]]
        assert rep["ccbro_gap_mean"] == pytest.approx(sum(gaps) / 2, abs=1e-5)
        assert rep["all_met_fraction"] == sum(s["all_passed"] for s in rep["sets"]) / 2
    assert "| free |" in result["repeated_markdown"]


def test_bad_checkpoint_item_is_named(tmp_path):
    with pytest.raises(SystemExit):
        bar_report.main(["--checkpoint", "maze=x.pt", "--out", str(tmp_path / "q.json")])
