"""The checkpoint-curve diagnostic evaluates every kept checkpoint at the requested spacing, per group of runs."""
from __future__ import annotations

import json
import shutil

import pytest

from flock_torchrl.analysis import checkpoint_curves
from flock_torchrl.evaluation import resolve_checkpoint


def _fake_run(root, name, files):
    (root / name / "checkpoints").mkdir(parents=True)
    for episodes, source in files:
        shutil.copy(resolve_checkpoint(source), root / name / "checkpoints" / f"episode_{episodes:07d}.pt")
    return root / name


def test_curves_follow_the_checkpoints_and_group_by_label(tmp_path):
    from flock_torchrl.evaluation import evaluate_checkpoint

    a = _fake_run(tmp_path, "a", [(2000, "pretrained:static_maddpg"), (3000, "pretrained:static_maddpg"),
                                  (4000, "pretrained:static_per_maddpg")])
    b = _fake_run(tmp_path, "b", [(2000, "pretrained:static_per_maddpg"), (4000, "pretrained:static_maddpg")])
    out = tmp_path / "curves.png"
    assert checkpoint_curves.main(
        [f"setting={a}", f"setting={b}", "--every", "2000", "--episodes", "8", "--seed", "5", "--out", str(out)]) == 0
    assert out.is_file()
    result = json.loads(out.with_suffix(".json").read_text())
    runs = result["groups"]["setting"]
    assert [r["episodes"] for r in runs] == [[2000, 4000], [2000, 4000]]  # 3000 is not a multiple of 2000
    expected = evaluate_checkpoint(resolve_checkpoint("pretrained:static_per_maddpg"), 8, 5)["ccbro"]
    assert runs[0]["ccbro"][1] == pytest.approx(expected, abs=1e-4)
    assert set(result["olfati_saber"]) == {"static"}


def test_a_run_without_checkpoints_is_named(tmp_path):
    (tmp_path / "empty" / "checkpoints").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="empty"):
        checkpoint_curves.main([f"x={tmp_path / 'empty'}", "--out", str(tmp_path / "c.png")])
