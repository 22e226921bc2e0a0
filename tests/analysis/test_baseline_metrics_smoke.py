"""Smoke run of flock_torchrl.analysis.baseline_metrics on a few episodes."""
import json

import pytest

from flock_torchrl.analysis import baseline_metrics


@pytest.mark.integration
def test_baseline_script_writes_json_table_and_figures(tmp_path, capsys):
    out = tmp_path / "baseline.json"
    assert baseline_metrics.main(["--episodes", "4", "--out", str(out), "--figures", str(tmp_path / "figs")]) == 0
    payload = json.loads(out.read_text())
    assert set(payload["results"]) == {"olfati_saber", "olfati_saber_literal", "random"}
    assert set(payload["results"]["random"]) == {"free", "static", "dynamic"}
    assert payload["results"]["olfati_saber"]["free"]["success"] == 1.0
    assert "| olfati_saber | static |" in capsys.readouterr().out
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["olfati_saber_dynamic.png", "olfati_saber_free.png", "olfati_saber_static.gif", "olfati_saber_static.png"]
