"""Property tests: invariants of the simulator under random configs and actions, over thousands of steps."""
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from flock_torchrl.envs import FlockingEnv


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    scenario=st.sampled_from(["free", "static", "dynamic"]),
    n_robots=st.integers(1, 8),
    n_obstacles=st.integers(0, 6),
    dt=st.floats(0.01, 0.5),
    action_scale=st.floats(0.0, 100.0),
    seed=st.integers(0, 2**16),
)
def test_invariants_hold_for_random_configs(scenario, n_robots, n_obstacles, dt, action_scale, seed):
    env = FlockingEnv(num_envs=8, scenario=scenario, seed=seed, n_robots=n_robots, n_obstacles=n_obstacles, dt=dt)
    generator = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(150):  # 25 examples x 150 steps x 8 envs: thousands of steps
        action = (torch.rand(8, n_robots, 2, generator=generator) * 2 - 1) * action_scale
        td["agents", "action"] = action
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
        speed = nxt["state", "robot_vel"].norm(dim=-1)
        assert bool((speed <= env.config.max_speed + 1e-5).all())
        assert bool((nxt["state", "robot_pos"].abs() <= env.config.arena_half_size + 1e-6).all())
        assert bool((nxt["state", "obstacle_pos"].abs() <= env.config.arena_half_size + 1e-6).all())
        assert bool(torch.isfinite(nxt["agents", "reward"]).all())
        assert bool(torch.isfinite(nxt["agents", "observation"]).all())
