"""The obstacle-contact split runs end to end, and each of its two splits adds up to CCBRO."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "obstacle_contacts.py"


def _module():
    spec = importlib.util.spec_from_file_location("obstacle_contacts", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_contact_splits_add_up_to_ccbro(tmp_path):
    from flock_torchrl.evaluate import evaluate_checkpoint

    out = tmp_path / "contacts.json"
    assert _module().main(["shipped=pretrained:dynamic_per_maddpg", "--episodes", "32", "--seed", "5",
                           "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert set(rows) == {"shipped", "Olfati-Saber"}
    for row in rows.values():
        assert row["waiting"] + row["transit"] == pytest.approx(row["ccbro"])
        assert row["near_target"] + row["elsewhere"] == pytest.approx(row["ccbro"])
        assert row["contacts_per_episode"] <= row["ccbro"] + 1e-9
    assert rows["shipped"]["ccbro"] == pytest.approx(evaluate_checkpoint("pretrained:dynamic_per_maddpg", 32, 5)["ccbro"],
                                                     abs=1e-4)
