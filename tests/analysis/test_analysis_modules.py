"""Every diagnostic runs as ``python -m flock_torchrl.analysis.<name>`` and keeps its default output paths."""
from __future__ import annotations

import runpy
import sys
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
