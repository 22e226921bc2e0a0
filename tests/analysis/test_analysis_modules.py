"""Every diagnostic runs as ``python -m flock_torchrl.analysis.<name>`` and keeps its default output paths."""
from __future__ import annotations

import runpy
import sys
import json
from pathlib import Path

import pytest

MODULES = ("bar_report", "baseline_metrics", "checkpoint_curves", "violation_timeline", "obstacle_contacts")


@pytest.mark.parametrize("name", MODULES)
def test_module_runs_as_a_command(name, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [name, "--help"])
    monkeypatch.delitem(sys.modules, f"flock_torchrl.analysis.{name}", raising=False)  # run it fresh, as -m does
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module(f"flock_torchrl.analysis.{name}", run_name="__main__")
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_default_outputs_stay_where_they_were():
    from flock_torchrl.analysis import bar_report, baseline_metrics

    assert bar_report.RESULTS == Path("benchmarks/results/quality_bar.json")
    assert baseline_metrics.RESULTS == Path("benchmarks/results/baseline_metrics.json")
    assert baseline_metrics.FIGURES == Path("docs/figures")


def test_the_bar_report_of_another_checkpoint_leaves_the_shipped_record_alone(tmp_path, monkeypatch, capsys):
    """With --checkpoint, the JSON goes where --out says, and nowhere without it (not over quality_bar.json)."""
    from flock_torchrl.analysis import bar_report

    monkeypatch.chdir(tmp_path)
    args = ["--scenarios", "static", "--episodes", "2", "--checkpoint", "static=pretrained:static_per_maddpg"]
    assert bar_report.main(args) == 0
    assert "| static |" in capsys.readouterr().out
    assert not (tmp_path / bar_report.RESULTS).exists()
    assert bar_report.main([*args, "--out", "mine.json"]) == 0
    assert json.loads((tmp_path / "mine.json").read_text())["results"]["static"]["learned"]["episodes"] == 2
