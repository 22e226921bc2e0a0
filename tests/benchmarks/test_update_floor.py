"""benchmarks/update_floor.py: its product timer counts the FLOPs it claims, and the script writes its tables.

The FLOP references are written out by hand for each shape (2·m·n·k per product), not taken from the script.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

BENCH_DIR = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH_DIR))
import update_floor  # noqa: E402


def test_product_timer_counts_every_kind_of_product_and_nothing_else() -> None:
    a, b = torch.randn(4, 5), torch.randn(5, 6)
    batch_a, batch_b = torch.randn(2, 3, 4), torch.randn(2, 4, 7)
    with update_floor.ProductTimer() as timer:
        torch.mm(a, b)  # 2*4*5*6 = 240
        torch.addmm(torch.zeros(4, 6), a, b)  # 240
        torch.bmm(batch_a, batch_b)  # 2 * (2*3*4*7) = 336
        torch.baddbmm(torch.zeros(2, 3, 7), batch_a, batch_b, out=torch.empty(2, 3, 7))  # 336
        torch.relu(a)  # not a product
        a.sum()
    assert timer.calls == 4
    assert timer.flops == 240 + 240 + 336 + 336
    assert timer.seconds >= 0.0


def test_product_timer_sees_autograds_backward_products() -> None:
    torch.manual_seed(0)
    layer = nn.Linear(5, 3)  # forward addmm [8, 5] @ [5, 3]: 2*8*5*3 = 240
    x = torch.randn(8, 5, requires_grad=True)
    with update_floor.ProductTimer() as timer:
        layer(x).sum().backward()
    # backward: grad_input [8, 3] @ [3, 5] (240) and grad_weight [3, 8] @ [8, 5] (240)
    assert timer.calls == 3
    assert timer.flops == 3 * 240


@pytest.mark.integration
def test_script_writes_the_update_and_round_tables(tmp_path: Path) -> None:
    throughput = {"stages": {"early": {impl: {"cpu": {
        "ms_per_round": total, "phase_ms_per_round": {"env": 2.0, "update": total - 4.0, "other": 2.0}}}
        for impl, total in (("ours", 20.0), ("bare", 25.0))}},
        "schedule": {"update_rounds": 30000},
        "projection": {"ours": {"cpu": {"total_min": 8.0, "training_min": 7.0}}}}
    source = tmp_path / "throughput.json"
    source.write_text(json.dumps(throughput))
    out = tmp_path / "floor.json"
    args = [sys.executable, str(BENCH_DIR / "update_floor.py"), "--batch", "64", "--rounds", "10", "--warmup", "1",
            "--peak-size", "128", "--peak-repeats", "3", "--throughput", str(source), "--out", str(out)]
    completed = subprocess.run(args, capture_output=True, text=True, timeout=300, check=False)
    assert completed.returncode == 0, completed.stderr
    result = json.loads(out.read_text())
    for name in ("bare", "batched"):
        row = result["update"]["rows"][name]
        assert row["products"] > 0 and row["round_ms"] > 0
        assert row["rest_ms"] == pytest.approx(row["round_ms"] - row["products_ms"])
    floor = result["round"]
    assert floor["target_round_ms"] == pytest.approx(0.6 * 25.0)
    assert floor["update_budget_ms"] == pytest.approx(15.0 - 4.0)
    # 9 min less 1 min outside the rounds, over 30,000 rounds: 16 ms per round
    assert floor["run"]["round_budget_ms"] == pytest.approx(8 * 60e3 / 30000)
    assert "| batched |" in completed.stdout
