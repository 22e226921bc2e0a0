"""benchmarks/train_throughput.py and its bare-torch reference benchmarks/bare_torch_maddpg.py.

The unit tests check that the reference does the work it claims (the rank law, new transitions on top, the
ring buffer, Algorithm 1's update semantics); the integration test runs the benchmark with ``--quick``.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from flock_torchrl.envs import FlockingConfig

BENCH_DIR = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH_DIR))  # bare_torch_maddpg imports plain_torch_flocking as a sibling module
import bare_torch_maddpg as bare  # noqa: E402


def _sampler(capacity: int, **overrides) -> bare.RankSampler:
    return bare.RankSampler(bare.BareConfig(capacity=capacity, **overrides))


def test_rank_sampler_draws_the_power_law_and_normalizes_weights() -> None:
    size, k, alpha = 1000, 1024, 0.7
    sampler = _sampler(size, alpha=alpha, beta=0.5)
    sampler.add(torch.arange(size))
    priority = torch.rand(size, generator=torch.Generator().manual_seed(1))
    sampler.update(torch.arange(size), priority, size)
    sampler.order = torch.argsort(sampler.priority[:size], descending=True)  # rank now, not after 100 updates
    sampler.recent = []
    top = int(sampler.order[0])
    draws, weights = [], []
    for _ in range(50):
        slots, weight = sampler.sample(size, k)
        draws.append(slots)
        weights.append(weight)
    draws = torch.cat(draws)
    p_top = 1.0 / sum(r ** -alpha for r in range(1, size + 1))
    expected = p_top * draws.numel()  # ~1340 draws of the largest priority
    assert abs(int((draws == top).sum()) - expected) < 5 * math.sqrt(expected)
    weight = torch.stack(weights)
    assert torch.allclose(weight.amax(1), torch.ones(50))
    # the largest priority is drawn most and weighted least: (S P(1))^-β over the batch's largest weight
    hit = draws.reshape(50, k) == top
    for row in range(50):
        assert torch.all(weight[row][hit[row]] == weight[row].min())
    lowest = (size * (size ** -alpha) * p_top) ** -0.5  # rank S, the largest possible weight
    assert float(weight[hit].min()) >= (size * p_top) ** -0.5 / lowest - 1e-6


def test_new_transitions_rank_on_top_until_the_next_sort() -> None:
    size = 200
    sampler = _sampler(size, alpha=5.0)  # steep: almost every draw lands on rank 1
    sampler.add(torch.arange(100))
    sampler.update(torch.arange(100), torch.full((100,), 0.1), 100)
    sampler.order, sampler.recent = torch.argsort(sampler.priority[:100], descending=True), []
    sampler.add(torch.arange(100, 110))
    slots, _ = sampler.sample(110, 512)
    assert int(torch.mode(slots).values) == 109  # the newest slot has rank 1
    assert float(sampler.priority[105]) == pytest.approx(1.0)  # max priority so far (the initial 1.0)


def test_ring_buffer_wraps_around() -> None:
    buffer = bare.RingBuffer(5, n=1, obs_dim=2, act_dim=1, device="cpu")
    def batch(start: int, count: int) -> dict[str, torch.Tensor]:
        values = torch.arange(start, start + count, dtype=torch.float32)
        return {"obs": values.view(-1, 1, 1).expand(-1, 1, 2), "act": values.view(-1, 1, 1),
                "next_obs": values.view(-1, 1, 1).expand(-1, 1, 2), "rew": values.view(-1, 1, 1),
                **{k: torch.zeros(count, 1, dtype=torch.bool) for k in ("term", "trunc", "done")}}
    assert buffer.extend(batch(0, 3)).tolist() == [0, 1, 2]
    assert buffer.extend(batch(3, 3)).tolist() == [3, 4, 0]
    assert len(buffer) == 5 and buffer.cursor == 1
    assert buffer.data["rew"][:, 0, 0].tolist() == [5.0, 1.0, 2.0, 3.0, 4.0]


def _small_trainer(tmp_path: Path) -> bare.BareMADDPGTrainer:
    cfg = bare.BareConfig(num_envs=8, eval_episodes=4, capacity=512, batch_size=32, learning_starts=64,
                          update_every=8, total_rounds=10, anneal_transitions=1000)
    return bare.BareMADDPGTrainer(cfg, FlockingConfig(scenario="static"), tmp_path)


def test_bare_update_round_follows_algorithm_1(tmp_path: Path) -> None:
    trainer = _small_trainer(tmp_path)
    while not trainer.updates_due():
        trainer.collect_step()
    assert len(trainer.buffer) == 64
    targets_before = [t.clone() for t in trainer.targets]
    priority_before = trainer.sampler.priority[:64].clone()
    trainer.update_round()
    tau = trainer.cfg.tau
    for before, after, source in zip(targets_before, trainer.targets, trainer.sources, strict=True):
        torch.testing.assert_close(after, before + tau * (source - before))
    assert (trainer.sampler.priority[:64] != priority_before).sum() > 0  # |δ| replaced the max priority
    assert trainer.sampler.updates == 3 and trainer.counters.update_rounds == 1
    # the actor loss reaches actor i only: the critic is read with detached weights
    batch = trainer.buffer.gather(torch.arange(32))
    trainer.critics.zero_grad(set_to_none=True)
    trainer.actors.zero_grad(set_to_none=True)
    trainer.actor_loss(1, batch).backward()
    assert all(p.grad is None or not p.grad.any() for p in trainer.critics.parameters())
    assert all(p.grad is None or not p.grad.any() for i in (0, 2) for p in trainer.actors[i].parameters())
    assert any(p.grad.abs().sum() > 0 for p in trainer.actors[1].parameters())


def test_bare_evaluate_and_save(tmp_path: Path) -> None:
    trainer = _small_trainer(tmp_path)
    for _ in range(10):
        trainer.collect_step()
    metrics = trainer.evaluate()
    assert 0.0 <= metrics["success"] <= 1.0 and metrics["mdbrt"] > 0
    assert metrics == trainer.evaluate()  # the same eval episodes every time
    payload = torch.load(trainer.save(), weights_only=True)
    assert payload["replay"]["data"]["obs"].shape == (80, 3, 39)
    assert (tmp_path / "checkpoints" / "episode_0000000.pt").is_file()


@pytest.mark.integration
def test_quick_benchmark_writes_expected_json(tmp_path: Path) -> None:
    out = tmp_path / "train_throughput.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(BENCH_DIR / "train_throughput.py"), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-5000:]
    assert "| metric | ours | bare torch | ours / bare |" in proc.stdout
    assert "| **total** |" in proc.stdout
    result = json.loads(out.read_text())
    assert result["machine"]["threads"] == 1
    assert result["settings"]["headline_clock"] == "cpu"
    sched = result["schedule"]
    # experiment=smoke: 80 episodes of 60 steps, eval and checkpoint every 40 episodes, one round per 100
    assert (sched["episodes"], sched["evaluations"], sched["figures"], sched["checkpoints"]) == (80, 2, 2, 2)
    assert sched["update_rounds"] == (80 * 60 - 1200) // 100
    assert list(result["stages"]) == ["early", "full"]
    for name, stage in result["stages"].items():
        for impl in ("ours", "bare"):
            assert len(stage["samples"][impl]) == result["settings"]["repeats"] == 3
            assert stage[impl]["rounds_per_block"] == 20 * 60 // 100  # 20 episodes of 60 steps at 20 envs
            assert stage[impl]["transitions_per_block"] == 20 * 60
            for clock in ("cpu", "wall"):
                row = stage[impl][clock]
                assert row["ms_per_round"] > 0
                assert row["rounds_per_s"] == pytest.approx(1e3 / row["ms_per_round"])
                assert sum(row["phase_shares"].values()) == pytest.approx(1.0)
                assert row["phase_ms_per_round"]["update"] > 0
        for clock in ("cpu", "wall"):
            assert stage["ratio"][clock]["ms_per_round"] == pytest.approx(
                stage["ours"][clock]["ms_per_round"] / stage["bare"][clock]["ms_per_round"])
    assert result["stages"]["full"]["ours"]["buffer_size"] == 10_000  # smoke capacity, filled
    for impl in ("ours", "bare"):
        for clock in ("cpu", "wall"):
            proj = result["projection"][impl][clock]
            parts = proj["fill_min"] + proj["training_min"] + proj["evaluation_min"] + proj["checkpoint_min"]
            assert proj["total_min"] == pytest.approx(parts) and proj["total_min"] > 0
    assert [c["ours"]["buffer_size"] for c in result["checkpoints"]][-1] == 10_000
    goal = result["goals"]["ratio_ours_bare"]
    assert goal["value"] == pytest.approx(result["projection"]["ours"]["cpu"]["total_min"]
                                          / result["projection"]["bare"]["cpu"]["total_min"])
