"""Smoke test of benchmarks/bench_scaling.py: a tiny run writes one row per N with the scaled goal radius."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_scaling.py"


@pytest.mark.integration
def test_tiny_scaling_run_writes_a_row_per_flock_size(tmp_path: Path) -> None:
    out = tmp_path / "scaling.json"
    subprocess.run([sys.executable, str(BENCH), "--robots", "3", "6", "7", "--full-max", "6", "--num-envs", "8",
                    "--steps", "2", "--repeats", "1", "--rounds", "1", "--episodes", "4", "--capacity", "2000",
                    "--out", str(out)], check=True, capture_output=True, text=True, timeout=600)
    rows = json.loads(out.read_text())["rows"]
    assert [row["n_robots"] for row in rows] == [3, 6, 7]
    assert [row["goal_radius"] for row in rows[:2]] == [0.125, 0.25]  # the corner lattice: 1 and 2 spacings of 0.125
    assert rows[2]["round_ms"] is None and rows[2]["set_round_ms"] is None and rows[2]["local_round_ms"] > 0
    assert rows[1]["local_round_ratio_to_n6"] == 1.0 and rows[2]["local_round_ratio_to_mlp"] is None
    assert all(row["local_env_steps_per_s"] > 0 for row in rows)
    rows = rows[:2]
    assert rows[0]["env_ratio_to_first"] == rows[0]["round_ratio_to_first"] == 1.0
    assert all(row["env_steps_per_s"] > 0 and row["round_ms"] > 0 and row["set_round_ms"] > 0 for row in rows)
    assert rows[0]["set_round_ratio_to_first"] == 1.0
    assert set(rows[1]["controller"]) == {"free", "static"}
