"""Smoke test of benchmarks/bench_replay.py: a --quick run writes the table and a complete JSON."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_replay.py"
SAMPLERS = ["rank_exact", "rank_lagged", "torchrl_prioritized", "random"]


@pytest.mark.integration
def test_quick_benchmark_writes_expected_json(tmp_path: Path) -> None:
    out = tmp_path / "replay.json"
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--quick", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| capacity | sampler |" in proc.stdout and "goal rank_exact:" in proc.stdout
    report = json.loads(out.read_text())
    assert report["machine"]["threads"] == 1 and report["settings"]["quick"]
    assert [result["capacity"] for result in report["results"]] == [2048, 16384]
    for result in report["results"]:
        assert [row["sampler"] for row in result["rows"]] == SAMPLERS
        assert result["rerank_ms_median"] > 0
        for row in result["rows"]:
            loops = report["settings"]["loops_per_sampler"]
            for key in ("sample", "rb_sample", "rb_update", "total", "rb_total"):
                assert row["cpu"][key]["n"] == loops and row["cpu"][key]["mean_us"] > 0
                assert row["wall"][key]["median_us"] > 0
            reference = result["rows"][2]["cpu"]["total"]["mean_us"]
            assert row["ratio_vs_torchrl"]["total_mean"] == pytest.approx(row["cpu"]["total"]["mean_us"] / reference)
    assert set(report["goals"]) == {"rank_exact", "rank_lagged"}
    assert 0 <= report["lag"]["boost"]["max"] < 100 and report["lag"]["demote"]["n"] == 3
    for goal in report["goals"].values():
        assert goal["met"] == (goal["ratio_total_mean"] <= goal["max_ratio_total_mean"])
