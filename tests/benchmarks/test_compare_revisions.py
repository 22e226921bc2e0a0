"""benchmarks/compare_revisions.py: pairs with swapped cores, per-pair ratios and their medians (the runs faked)."""
from __future__ import annotations

import importlib.util
import json
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "compare_revisions.py"


def _script():
    spec = importlib.util.spec_from_file_location("compare_revisions", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _result(round_ms: float, update_ms: float) -> dict:
    return {"stages": {"early": {"ours": {"cpu": {"ms_per_round": round_ms,
                                                  "phase_ms_per_round": {"update": update_ms}}}}}}


def test_each_pair_swaps_the_cores_and_the_medians_are_of_the_pairs_ratios(monkeypatch, tmp_path, capsys) -> None:
    script = _script()
    monkeypatch.setattr(script.shutil, "which", lambda name: f"/usr/bin/{name}")
    monkeypatch.setattr(script.os, "cpu_count", lambda: 2)
    made, calls = [], []
    monkeypatch.setattr(script, "worktree", lambda label, revision, root: made.append((label, revision)) or root)
    # revision b is 1.2x, 1.0x, 1.1x revision a per round in three pairs; the core a revision ran on slows it 10%
    rounds = iter([(20.0, 24.0), (20.0, 20.0), (20.0, 22.0)])

    def run_pair(trees, cores, args, out):
        calls.append((dict(cores), list(args)))
        a, b = next(rounds)
        return {"a": _result(a, a / 2), "b": _result(b, b / 2)}

    monkeypatch.setattr(script, "run_pair", run_pair)
    out = tmp_path / "cmp.json"
    assert script.main(["v1", "v2", "--pairs", "3", "--out", str(out), "--", "--quick"]) == 0
    assert made == [("a", "v1"), ("b", "v2")]
    assert [c for c, _ in calls] == [{"a": 0, "b": 1}, {"a": 1, "b": 0}, {"a": 0, "b": 1}]
    assert all(args == ["--quick"] for _, args in calls)
    result = json.loads(out.read_text())
    assert [round(row["round_ratio"], 6) for row in result["pairs"]] == [1.2, 1.0, 1.1]
    assert result["median"]["round_ratio"] == pytest.approx(1.1)
    assert result["median"]["update_ratio"] == pytest.approx(1.1)
    assert (result["a"], result["b"]) == ("v1", "v2")
    assert "| round | 1.100x |" in capsys.readouterr().out


def test_one_pair_is_refused_naming_the_value(capsys) -> None:
    with pytest.raises(SystemExit):
        _script().main(["v1", "v2", "--pairs", "1"])
    assert "--pairs must be at least 2 (one per core order), got 1" in capsys.readouterr().err


def test_a_revision_git_cannot_check_out_is_one_line_naming_it_and_leaves_no_worktree(monkeypatch, capsys) -> None:
    script = _script()
    monkeypatch.setattr(script.shutil, "which", lambda name: f"/usr/bin/{name}")
    monkeypatch.setattr(script.os, "cpu_count", lambda: 2)
    before = subprocess.run(["git", "-C", str(script.REPO), "worktree", "list"], capture_output=True, text=True).stdout
    assert script.main(["HEAD", "no-such-revision-xyz", "--pairs", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'no-such-revision-xyz'" in err
    after = subprocess.run(["git", "-C", str(script.REPO), "worktree", "list"], capture_output=True, text=True).stdout
    assert after == before
