"""benchmarks/paper_run_wall.py: it times a real flock-train run, reads that run's final evaluation, and sets it
beside a projection, with a host probe before and after.

The reference for the final evaluation is the run's own ``train.log``, read here with a pattern of the test's
own; the projection is a hand-written JSON, so the ratio is checked against arithmetic done here.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCH_DIR = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH_DIR))
import paper_run_wall  # noqa: E402


def test_final_evaluation_reads_the_last_line_and_none_without_one(tmp_path: Path) -> None:
    log = tmp_path / "train.log"
    log.write_text("[x] final evaluation: {'success': 0.5}\nnoise\n"
                   "[y] final evaluation: {'ccbrr': 1.0, 'success': 0.75}\n")
    assert paper_run_wall.final_evaluation(log) == {"ccbrr": 1.0, "success": 0.75}
    log.write_text("no evaluation yet\n")
    assert paper_run_wall.final_evaluation(log) is None
    assert paper_run_wall.final_evaluation(tmp_path / "missing.log") is None


def test_a_wrong_override_fails_before_any_run(tmp_path: Path) -> None:
    completed = subprocess.run(
        [sys.executable, str(BENCH_DIR / "paper_run_wall.py"), "train.episodez=3", "--out", str(tmp_path / "w.json")],
        capture_output=True, text=True, check=False,
    )
    assert completed.returncode != 0
    assert "episodez" in completed.stderr
    assert not (tmp_path / "w.json").exists()


@pytest.mark.integration
def test_smoke_run_is_timed_and_compared_with_its_projection(tmp_path: Path) -> None:
    projection = tmp_path / "throughput.json"
    projection.write_text(json.dumps({"projection": {"ours": {"wall": {"total_min": 0.5}}}}))
    out, run_dir = tmp_path / "wall.json", tmp_path / "run"
    completed = subprocess.run(
        [sys.executable, str(BENCH_DIR / "paper_run_wall.py"), "experiment=smoke", "--run-dir", str(run_dir),
         "--projection", str(projection), "--probe-rounds", "10", "--out", str(out)],
        capture_output=True, text=True, check=False, timeout=600,
    )
    assert completed.returncode == 0, completed.stdout + completed.stderr
    result = json.loads(out.read_text())
    assert result["episodes"] == 80  # experiment=smoke
    assert result["goal_met"] is None  # the 9-minute goal is for the paper's 60,000 episodes only
    assert 0 < result["cpu_s"] and 0 < result["wall_s"]
    assert result["wall_min"] == pytest.approx(result["wall_s"] / 60)
    assert 0 < result["host_probe"]["before_ms"] and 0 < result["host_probe"]["after_ms"]
    assert result["measured_over_projected"] == pytest.approx(result["wall_min"] / 0.5)
    logged = re.findall(r"final evaluation: \{.*'success': ([0-9.e-]+)", (run_dir / "train.log").read_text())
    assert logged and result["final_evaluation"]["success"] == pytest.approx(float(logged[-1]))
    assert any(run_dir.rglob("*.pt"))  # the timed run wrote its checkpoints
