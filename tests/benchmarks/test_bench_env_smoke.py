"""Smoke test of benchmarks/bench_env.py; its plain-torch references must compute what FlockingEnv computes."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from flock_torchrl.envs import FlockingEnv, RewardConfig

BENCH_DIR = Path(__file__).resolve().parents[2] / "benchmarks"
TERMS = ("goal", "separation", "cohesion", "obstacle", "smooth", "consensus", "wall", "speed")


def _plain_module():
    spec = importlib.util.spec_from_file_location("plain_torch_flocking", BENCH_DIR / "plain_torch_flocking.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, module)  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.integration
def test_quick_benchmark_writes_expected_json(tmp_path: Path) -> None:
    out = tmp_path / "env.json"
    proc = subprocess.run(
        [sys.executable, str(BENCH_DIR / "bench_env.py"), "--quick", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| B | FlockingEnv | plain torch | VMAS |" in proc.stdout
    result = json.loads(out.read_text())
    assert result["machine"]["threads"] == 1
    assert result["settings"]["clock"] == "cpu"
    for key in ("torch", "torchrl", "cpu_count", "vmas"):
        assert key in result["machine"]
    assert [row["num_envs"] for row in result["results"]] == [1, 16]
    vmas_installed = importlib.util.find_spec("vmas") is not None
    for row in result["results"]:
        for impl in ("flocking", "flocking_nearest", "flocking_rollout", "flocking_raw", "plain_torch", "plain_torch_envlast"):
            assert row[f"{impl}_steps_per_s"] > 0
            for clock in ("cpu", "wall"):
                assert len(row["samples"][clock][impl]) == result["settings"]["repeats"]
            assert row["wall_clock_steps_per_s"][impl] > 0
        assert row["ratio_flocking_nearest_flocking"] == pytest.approx(
            row["flocking_nearest_steps_per_s"] / row["flocking_steps_per_s"])
        assert row["ratio_flocking_plain"] == pytest.approx(
            row["flocking_steps_per_s"] / row["plain_torch_steps_per_s"]
        )
        if vmas_installed:
            assert row["vmas_steps_per_s"] > 0
            assert row["ratio_flocking_vmas"] == pytest.approx(row["flocking_steps_per_s"] / row["vmas_steps_per_s"])
        else:
            assert row["vmas_steps_per_s"] is None and row["ratio_flocking_vmas"] is None
    assert result["goals"]["flocking_at_1"]["min"] == 3000


def _load_state(sim, state) -> None:
    if hasattr(sim, "set_public_state"):
        sim.set_public_state(state, state["step_count"])
        return
    sim.pos, sim.vel = state["robot_pos"].clone(), state["robot_vel"].clone()
    sim.obs_pos, sim.obs_vel = state["obstacle_pos"].clone(), state["obstacle_vel"].clone()
    sim.target, sim.steps = state["target_pos"].clone(), state["step_count"].clone()


@pytest.mark.parametrize("compile_kernel", [False, pytest.param(True, marks=pytest.mark.integration)])
@pytest.mark.parametrize("layout", ["PlainTorchFlocking", "PlainTorchFlockingEnvLast"])
@pytest.mark.parametrize("scenario, obstacle_order", [("static", "index"), ("dynamic", "index"), ("dynamic", "nearest")])
def test_plain_reference_matches_flocking_env_step(
    scenario: str, obstacle_order: str, layout: str, compile_kernel: bool
) -> None:
    """From FlockingEnv's own state, one plain step gives FlockingEnv's observation, terms, reward and state."""
    num_envs = 32
    # our terms switched on (weights, cap, collision costs, speed limit, look-ahead), so that the reward check
    # covers every term
    env = FlockingEnv(num_envs=num_envs, scenario=scenario, seed=0, obstacle_order=obstacle_order,
                      compile_kernel=compile_kernel, reward=RewardConfig(
        w_consensus=0.5, w_wall=0.7, cohesion_cap=0.05, collision_cost=0.05, obstacle_collision_cost=0.05,
        w_speed=0.6, speed_limit=1.0, obstacle_lookahead=0.3,
    ))
    sim = getattr(_plain_module(), layout)(num_envs, env.config, seed=1)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(65):  # crosses one truncation + reset
        _load_state(sim, td["state"])
        action = (torch.rand(num_envs, 3, 2, generator=gen) * 2 - 1) * env.config.max_force
        td.set(("agents", "action"), action)
        stepped, td = env.step_and_maybe_reset(td)
        nxt, out = stepped["next"], sim.step(action)
        torch.testing.assert_close(nxt["agents", "observation"], out.observation, atol=1e-5, rtol=0)
        for key, value in out.state.items():
            torch.testing.assert_close(nxt["state", key], value, atol=1e-6, rtol=0)
        for term in TERMS:
            # arccos near 1 amplifies float32 rounding of the cosine: a looser bound for the smoothness term
            atol = 1e-3 if term == "smooth" else 1e-5
            torch.testing.assert_close(nxt["agents", "info", f"reward_{term}"], out.terms[term], atol=atol, rtol=0)
        torch.testing.assert_close(nxt["agents", "reward"], out.reward, atol=1e-4, rtol=0)
        assert torch.equal(nxt["truncated"], out.truncated)


@pytest.mark.parametrize("layout", ["PlainTorchFlocking", "PlainTorchFlockingEnvLast"])
def test_plain_reference_resets_finished_envs(layout: str) -> None:
    """After 60 steps every env is truncated and step_and_maybe_reset puts the robots back at the start."""
    plain = _plain_module()
    env = FlockingEnv(num_envs=4, scenario="static", seed=0)
    sim = getattr(plain, layout)(4, env.config, seed=0)
    sim.reset()
    action = torch.full((4, 3, 2), 0.5)
    for step in range(60):
        stepped, after = sim.step_and_maybe_reset(action)
        assert bool(stepped.truncated.all()) == (step == 59)
    starts = torch.tensor(plain.PAPER_START_N3).expand(4, -1, -1)
    torch.testing.assert_close(after.state["robot_pos"], starts)
    assert after.state["robot_vel"].abs().max() == 0
    clearance = (after.state["obstacle_pos"].unsqueeze(2) - starts.unsqueeze(1)).norm(dim=-1)
    assert clearance.min() >= env.config.spawn_clearance
