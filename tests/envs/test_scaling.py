"""The task for N robots: the goal radius ρ_g(N), the obstacle clearance and the controller follow one rule."""
from __future__ import annotations

import itertools
import math

import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from flock_torchrl.envs import FlockingConfig, FlockingEnv
from flock_torchrl.envs.scaling import goal_lattice_norms, goal_radius
from flock_torchrl.metrics.episode import episode_metrics
from flock_torchrl.policies import OlfatiSaberController

SPACING = 0.125


class _Still(TensorDictModuleBase):
    """Zero force for every robot."""

    in_keys, out_keys = [("agents", "observation")], [("agents", "action")]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict["agents", "observation"]
        return tensordict.set(("agents", "action"), observation.new_zeros(*observation.shape[:-1], 2))


def corner_places(spacing: float, window: int = 30) -> list[tuple[float, float]]:
    """Every triangular-lattice place in the quadrant x, y >= 0, nearest the corner first (float geometry)."""
    places = []
    for row in range(window):
        for col in range(-window, window):
            x, y = spacing * (col + row / 2), spacing * row * math.sqrt(3) / 2
            if x >= -1e-12:
                places.append((x, y))
    return sorted(places, key=lambda p: math.hypot(*p))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 10, 20, 37])
def test_goal_radius_is_the_distance_of_the_nth_nearest_place(n: int) -> None:
    places = corner_places(SPACING)
    expected = max(0.125, math.hypot(*places[n - 1]))
    assert goal_radius(n, SPACING, 0.125) == pytest.approx(expected, abs=1e-12)
    assert goal_lattice_norms(n) == tuple(sorted(round((math.hypot(*p) / SPACING) ** 2) for p in places[:n]))


@pytest.mark.parametrize("n", [4, 6, 10, 20])
def test_n_robots_fit_in_a_corner_goal_disk_apart(n: int) -> None:
    config = FlockingConfig(scenario="free", n_robots=n)
    half = config.arena_half_size
    robots = [(half - x, half - y) for x, y in corner_places(config.goal_spacing)[:n]]  # target at the corner
    for first, second in itertools.combinations(robots, 2):
        assert math.dist(first, second) >= config.goal_spacing - 1e-12
    for robot in robots:
        assert math.dist(robot, (half, half)) <= config.goal_radius + 1e-12
        assert all(-half <= coordinate <= half for coordinate in robot)


def test_three_robots_keep_the_paper_task_exactly() -> None:
    for n in (1, 2, 3):
        config = FlockingConfig(n_robots=n)
        assert config.goal_radius == config.rho_g == 0.125
        assert config.target_clearance == config.spawn_clearance
        assert OlfatiSaberController(config).goal_tolerance == 0.0


def test_goal_radius_grows_with_n_and_clearance_with_it() -> None:
    radii = [FlockingConfig(n_robots=n).goal_radius for n in (3, 6, 10, 20)]
    assert radii == sorted(radii) and radii[1] == pytest.approx(0.25)
    config = FlockingConfig(n_robots=6)
    assert config.target_clearance == pytest.approx(config.spawn_clearance + 0.125)


def test_bad_goal_spacing_is_named() -> None:
    with pytest.raises(ValueError, match="goal_spacing"):
        FlockingConfig(goal_spacing=0.0).validate()
    with pytest.raises(ValueError, match="n must be an int >= 1"):
        goal_lattice_norms(0)


def test_success_and_reward_use_the_scaled_radius() -> None:
    env = FlockingEnv(num_envs=1, scenario="free", n_robots=6, seed=0)
    env.reset()
    half = env.config.arena_half_size
    robots = torch.tensor([[(half - x, half - y) for x, y in corner_places(env.config.goal_spacing)[:6]]])
    start = env.set_state(robot_pos=robots, robot_vel=torch.zeros_like(robots),
                          target_pos=torch.tensor([[half, half]]), step_count=torch.tensor([[env.config.max_steps - 1]]))
    td = env.rollout(1, _Still(), auto_reset=False, tensordict=start)
    goal = td["next", "agents", "info", "reward_goal"]
    assert torch.all(goal == env.config.reward.r_goal)  # every robot is inside ρ_g(6) = 0.25, none inside 0.125
    metrics = episode_metrics(td, env.config)
    assert metrics["success"] == 1.0 and metrics["ccbrr"] == 0.0


def test_obstacles_spawn_clear_of_the_wider_goal_disk() -> None:
    env = FlockingEnv(num_envs=256, scenario="static", n_robots=10, seed=3)
    td = env.reset()
    gap = (td["state", "obstacle_pos"] - td["state", "target_pos"].unsqueeze(-2)).norm(dim=-1)
    assert float(gap.min()) >= env.config.target_clearance


def test_controller_spreads_six_robots_over_the_goal_disk() -> None:
    env = FlockingEnv(num_envs=50, scenario="free", n_robots=6, seed=11)
    with torch.no_grad():
        rollout = env.rollout(env.config.max_steps, OlfatiSaberController(env.config), break_when_any_done=False)
    metrics = episode_metrics(rollout, env.config)
    assert metrics["success"] >= 0.9 and metrics["ccbrr"] <= 1.0


def brute_force_cohesion(pos: torch.Tensor, k: int, rho_c: float, r_comm: float, cap: float) -> torch.Tensor:
    """Eq. (15) over robot i's k nearest others, pair by pair (ties broken by index; none occur here)."""
    n = pos.shape[0]
    out = torch.zeros(n)
    for i in range(n):
        dists = sorted((float((pos[i] - pos[j]).norm()), j) for j in range(n) if j != i)
        for d, _ in dists[:k]:
            out[i] += r_comm if d <= rho_c else -min(d - rho_c, cap)
    return out


@pytest.mark.parametrize("n, k", [(2, 1), (3, 2), (4, 2), (6, 3), (10, 5)])
def test_cohesion_reads_the_half_flock_nearest_others(n: int, k: int) -> None:
    env = FlockingEnv(num_envs=1, scenario="free", n_robots=n, seed=1)
    assert env.config.cohesion_neighbours == k
    env.reset()
    g = torch.Generator().manual_seed(n)
    robots = 0.3 * torch.rand(1, n, 2, generator=g) - 0.5  # some pairs within rho_c, some not
    start = env.set_state(robot_pos=robots, robot_vel=torch.zeros_like(robots))
    td = env.rollout(1, _Still(), auto_reset=False, tensordict=start)
    r = env.config.reward
    expected = brute_force_cohesion(robots[0], k, env.config.penalty_thresholds[1], r.r_comm, r.cohesion_cap)
    torch.testing.assert_close(td["next", "agents", "info", "reward_cohesion"][0, 0, :, 0], expected)


def test_the_cohesion_rule_keeps_a_split_flock_penalised() -> None:
    # two triangles far apart: every robot has its 2 nearest in its own triangle, its 3rd across the gap
    triangle = torch.tensor([[0.0, 0.0], [0.1, 0.0], [0.05, 0.0866]])
    pos = torch.cat([triangle - 0.6, triangle + 0.2])
    config = FlockingConfig(scenario="free", n_robots=6)
    r, rho_c = config.reward, config.penalty_thresholds[1]
    assert torch.all(brute_force_cohesion(pos, 2, rho_c, r.r_comm, r.cohesion_cap) > 0)  # a split would pay nothing
    assert torch.all(brute_force_cohesion(pos, config.cohesion_neighbours, rho_c, r.r_comm, r.cohesion_cap) < 0)
