"""The obstacle-contact split runs end to end, and each of its two splits adds up to CCBRO."""
from __future__ import annotations

import json

import pytest

from flock_torchrl.analysis import obstacle_contacts


def test_contact_splits_add_up_to_ccbro(tmp_path):
    from flock_torchrl.evaluation import evaluate_checkpoint

    out = tmp_path / "contacts.json"
    assert obstacle_contacts.main(["shipped=pretrained:dynamic_per_maddpg", "--episodes", "32", "--seed", "5",
                                   "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert set(rows) == {"shipped", "Olfati-Saber"}
    for row in rows.values():
        assert row["waiting"] + row["transit"] == pytest.approx(row["ccbro"])
        assert row["near_target"] + row["elsewhere"] == pytest.approx(row["ccbro"])
        assert row["contacts_per_episode"] <= row["ccbro"] + 1e-9
    assert rows["shipped"]["ccbro"] == pytest.approx(evaluate_checkpoint("pretrained:dynamic_per_maddpg", 32, 5)["ccbro"],
                                                     abs=1e-4)
