"""FlockingEnv: specs, dynamics, rewards, perception, resets, seeding, bad input."""
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from flock_torchrl.envs import REWARD_TERM_KEYS, FlockingConfig, FlockingEnv, RewardConfig
from flock_torchrl.envs.kernel import AutoCompile
from flock_torchrl.envs.perception import nearest_first, observation_dim, place_in_slots
from flock_torchrl.envs.rewards import closest_approach


def zero_action(env: FlockingEnv) -> torch.Tensor:
    return torch.zeros(env.num_envs, env.n_robots, 2)


def step_with(env: FlockingEnv, action: torch.Tensor):
    td = env.set_state()  # current observation tensordict
    td["agents", "action"] = action
    return env.step(td)["next"]


@pytest.mark.parametrize("scenario", ["free", "static", "dynamic"])
@pytest.mark.parametrize("num_envs", [1, 16])
def test_check_env_specs(scenario, num_envs):
    env = FlockingEnv(num_envs=num_envs, scenario=scenario, seed=0)
    check_env_specs(env)


def test_public_contract_shapes():
    env = FlockingEnv(num_envs=4, scenario="static", seed=0)
    td = env.rollout(60)
    assert td["agents", "observation"].shape == (4, 60, 3, observation_dim(3, 5))
    assert td["agents", "action"].shape == (4, 60, 3, 2)
    assert td["next", "agents", "reward"].shape == (4, 60, 3, 1)
    for key in ("done", "terminated", "truncated"):
        assert td["next", key].shape == (4, 60, 1)
    assert td["state", "robot_pos"].shape == (4, 60, 3, 2)
    assert td["state", "obstacle_pos"].shape == (4, 60, 5, 2)
    assert td["state", "target_pos"].shape == (4, 60, 2)
    for key in REWARD_TERM_KEYS:
        assert td["next", "agents", "info", key].shape == (4, 60, 3, 1)
    spec = env.full_action_spec["agents", "action"]
    assert float(spec.space.high.max()) == pytest.approx(2.0)


def test_episode_truncates_after_60_steps():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    td = env.rollout(60)
    truncated = td["next", "truncated"].squeeze(-1)
    assert not truncated[:, :-1].any() and truncated[:, -1].all()
    assert not td["next", "terminated"].any()
    assert torch.equal(td["next", "done"], td["next", "truncated"])


def test_euler_dynamics_clip_acceleration_and_use_old_velocity():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0, n_robots=1)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0]]]), robot_vel=torch.tensor([[[1.0, 0.0]]]))
    out = step_with(env, torch.tensor([[[3.0, 4.0]]]))  # |a| = 5 is clipped to 2: a = (1.2, 1.6)
    torch.testing.assert_close(out["state", "robot_pos"][0, 0], torch.tensor([0.1, 0.0]))
    torch.testing.assert_close(out["state", "robot_vel"][0, 0], torch.tensor([1.12, 0.16]))


def test_speed_is_clipped_to_two():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0, n_robots=1)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0]]]), robot_vel=torch.tensor([[[1.95, 0.0]]]))
    out = step_with(env, torch.tensor([[[2.0, 0.0]]]))
    torch.testing.assert_close(out["state", "robot_vel"][0, 0], torch.tensor([2.0, 0.0]))


def test_wall_clamps_position_and_zeroes_outward_velocity():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0, n_robots=1)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[0.95, 0.0]]]), robot_vel=torch.tensor([[[1.0, 0.5]]]))
    out = step_with(env, torch.zeros(1, 1, 2))
    torch.testing.assert_close(out["state", "robot_pos"][0, 0], torch.tensor([1.0, 0.05]))
    torch.testing.assert_close(out["state", "robot_vel"][0, 0], torch.tensor([0.0, 0.5]))


def test_dynamic_obstacles_bounce_off_walls():
    env = FlockingEnv(num_envs=1, scenario="dynamic", seed=0, n_obstacles=1)
    env.reset()
    env.set_state(obstacle_pos=torch.tensor([[[0.98, 0.0]]]), obstacle_vel=torch.tensor([[[0.5, 0.1]]]))
    out = step_with(env, zero_action(env))
    torch.testing.assert_close(out["state", "obstacle_pos"][0, 0], torch.tensor([0.97, 0.01]))
    torch.testing.assert_close(out["state", "obstacle_vel"][0, 0], torch.tensor([-0.5, 0.1]))


def test_static_obstacles_do_not_move():
    env = FlockingEnv(num_envs=3, scenario="static", seed=0)
    td = env.rollout(20)
    assert torch.equal(td["next", "state", "obstacle_pos"][:, -1], td["state", "obstacle_pos"][:, 0])


# the paper's eq. (14)-(16): no margins, no collision costs, no cap
PAPER_MARGINS = {"separation_margin": 0.0, "cohesion_margin": 0.0, "obstacle_margin": 0.0, "collision_cost": 0.0,
                 "obstacle_collision_cost": 0.0, "cohesion_cap": None}


def _two_robot_env(**reward):
    config = FlockingConfig(scenario="free", n_robots=2, reward=RewardConfig(**{**PAPER_MARGINS, **reward}))
    env = FlockingEnv(num_envs=1, config=config, seed=0)
    env.reset()
    return env


def test_goal_term_inside_and_outside_target():
    env = _two_robot_env(r_goal=5.0)
    env.set_state(
        robot_pos=torch.tensor([[[0.85, 0.9], [0.0, 0.0]]]),
        target_pos=torch.tensor([[0.9, 0.9]]),
    )
    out = step_with(env, torch.zeros(1, 2, 2))
    goal = out["agents", "info", "reward_goal"][0, :, 0]
    assert goal[0].item() == pytest.approx(5.0)
    assert goal[1].item() == pytest.approx(-math.hypot(0.9, 0.9), rel=1e-5)


def test_separation_and_cohesion_terms():
    env = _two_robot_env(r_avoid=0.5, r_comm=0.25)
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0], [0.06, 0.0]]]))
    out = step_with(env, torch.zeros(1, 2, 2))
    sep = out["agents", "info", "reward_separation"][0, :, 0]
    coh = out["agents", "info", "reward_cohesion"][0, :, 0]
    torch.testing.assert_close(sep, torch.tensor([-0.04, -0.04]))
    torch.testing.assert_close(coh, torch.tensor([0.25, 0.25]))
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0], [0.3, 0.0]]]))
    out = step_with(env, torch.zeros(1, 2, 2))
    torch.testing.assert_close(out["agents", "info", "reward_separation"][0, :, 0], torch.tensor([0.5, 0.5]))
    torch.testing.assert_close(out["agents", "info", "reward_cohesion"][0, :, 0], torch.tensor([-0.1, -0.1]))


def test_obstacle_term_sums_over_obstacles():
    env = FlockingEnv(num_envs=1, scenario="static", seed=0, n_robots=1, n_obstacles=2,
                      reward=RewardConfig(**PAPER_MARGINS, r_obstacle=0.3))
    env.reset()
    env.set_state(
        robot_pos=torch.tensor([[[0.0, 0.0]]]),
        obstacle_pos=torch.tensor([[[0.07, 0.0], [0.5, 0.5]]]),
    )
    out = step_with(env, torch.zeros(1, 1, 2))
    assert out["agents", "info", "reward_obstacle"].item() == pytest.approx(-(0.1 - 0.07) + 0.3, rel=1e-5)


def test_margins_move_the_penalty_thresholds_not_the_metrics():
    # rho_n = 0.1, rho_c = 0.2: with margins 0.03 / 0.04 the penalty-free band is [0.13, 0.16].
    env = _two_robot_env(r_avoid=0.5, r_comm=0.25, separation_margin=0.03, cohesion_margin=0.04)
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0], [0.12, 0.0]]]))  # no collision, inside the margin
    out = step_with(env, torch.zeros(1, 2, 2))
    torch.testing.assert_close(out["agents", "info", "reward_separation"][0, :, 0], torch.tensor([-0.01, -0.01]))
    torch.testing.assert_close(out["agents", "info", "reward_cohesion"][0, :, 0], torch.tensor([0.25, 0.25]))
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0], [0.18, 0.0]]]))  # connected, beyond the margin
    out = step_with(env, torch.zeros(1, 2, 2))
    torch.testing.assert_close(out["agents", "info", "reward_separation"][0, :, 0], torch.tensor([0.5, 0.5]))
    torch.testing.assert_close(out["agents", "info", "reward_cohesion"][0, :, 0], torch.tensor([-0.02, -0.02]))


def test_obstacle_margin_widens_the_obstacle_penalty():
    env = FlockingEnv(num_envs=1, scenario="static", seed=0, n_robots=1, n_obstacles=1,
                      reward=RewardConfig(**{**PAPER_MARGINS, "obstacle_margin": 0.05, "r_obstacle": 0.3}))
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0]]]), obstacle_pos=torch.tensor([[[0.12, 0.0]]]))
    out = step_with(env, torch.zeros(1, 1, 2))
    assert out["agents", "info", "reward_obstacle"].item() == pytest.approx(-(0.15 - 0.12), rel=1e-5)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("separation_margin", -0.01, "separation_margin must be >= 0"),
        ("obstacle_margin", float("nan"), "obstacle_margin must be finite"),
        ("cohesion_margin", 0.08, "no admissible robot spacing: rho_n \\+ separation_margin = 0.13 > "
                                  "rho_c - cohesion_margin = 0.12"),
    ],
)
def test_bad_margins_name_the_value(field, value, match):
    reward = RewardConfig(**{**PAPER_MARGINS, "separation_margin": 0.03, field: value})
    with pytest.raises(ValueError, match=match):
        FlockingConfig(scenario="free", reward=reward).validate()


def test_smooth_term_is_minus_turning_angle():
    config = FlockingConfig(scenario="free", n_robots=1, dt=1.0)
    env = FlockingEnv(num_envs=1, config=config, seed=0)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[-0.5, -0.5]]]), robot_vel=torch.tensor([[[1.0, 0.0]]]))
    out = step_with(env, torch.tensor([[[-1.0, 1.0]]]))  # v: (1, 0) -> (0, 1)
    assert out["agents", "info", "reward_smooth"].item() == pytest.approx(-math.pi / 2, rel=1e-5)
    env.set_state(robot_vel=torch.zeros(1, 1, 2))
    out = step_with(env, torch.tensor([[[1.0, 0.0]]]))  # from rest: the angle is undefined, term is 0
    assert out["agents", "info", "reward_smooth"].item() == 0.0


def test_consensus_term_is_minus_summed_relative_speed():
    config = FlockingConfig(scenario="free", n_robots=3, dt=1.0, max_accel=10.0, max_speed=10.0)
    env = FlockingEnv(num_envs=1, config=config, seed=0)
    env.reset()
    env.set_state(robot_vel=torch.zeros(1, 3, 2))
    out = step_with(env, torch.tensor([[[3.0, 0.0], [0.0, 4.0], [3.0, 0.0]]]))  # v after: (3,0), (0,4), (3,0)
    # robot 0: |v0 - v1| = 5, |v0 - v2| = 0; robot 1: 5 + 5; robot 2: 5 + 0
    expected = torch.tensor([[[-5.0], [-10.0], [-5.0]]])
    torch.testing.assert_close(out["agents", "info", "reward_consensus"], expected)


def test_cohesion_cap_bounds_the_penalty_of_one_pair():
    reward = RewardConfig(cohesion_margin=0.0, cohesion_cap=0.1)
    config = FlockingConfig(scenario="free", n_robots=2, reward=reward)
    env = FlockingEnv(num_envs=1, config=config, seed=0)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[-0.5, 0.0], [0.0, 0.0]]]), robot_vel=torch.zeros(1, 2, 2))
    out = step_with(env, torch.zeros(1, 2, 2))  # 0.5 apart: the excess 0.3 is capped at 0.1
    torch.testing.assert_close(out["agents", "info", "reward_cohesion"], torch.full((1, 2, 1), -0.1))
    env.set_state(robot_pos=torch.tensor([[[-0.25, 0.0], [0.0, 0.0]]]), robot_vel=torch.zeros(1, 2, 2))
    out = step_with(env, torch.zeros(1, 2, 2))  # 0.25 apart: below the cap, eq. (15) as is
    torch.testing.assert_close(out["agents", "info", "reward_cohesion"], torch.full((1, 2, 1), -0.05))


@pytest.mark.parametrize("key", ["collision_cost", "obstacle_collision_cost"])
def test_negative_collision_cost_is_named(key):
    with pytest.raises(ValueError, match=f"reward.{key} must be >= 0"):
        FlockingConfig(reward=RewardConfig(**{key: -0.1})).validate()


@pytest.mark.parametrize("cap", [0.0, -1.0, float("nan")])
def test_cohesion_cap_must_be_positive(cap):
    with pytest.raises(ValueError, match="cohesion_cap"):
        FlockingConfig(reward=RewardConfig(cohesion_cap=cap)).validate()


def test_collision_cost_applies_inside_the_bare_safety_distance_only():
    reward = RewardConfig(separation_margin=0.025, collision_cost=0.5, r_avoid=0.0)
    config = FlockingConfig(scenario="free", n_robots=2, reward=reward)
    env = FlockingEnv(num_envs=1, config=config, seed=0)
    env.reset()
    for gap, expected in [(0.11, 0.11 - 0.125), (0.09, 0.09 - 0.125 - 0.5)]:  # outside / inside rho_n = 0.1
        env.set_state(robot_pos=torch.tensor([[[0.0, 0.0], [gap, 0.0]]]), robot_vel=torch.zeros(1, 2, 2))
        out = step_with(env, torch.zeros(1, 2, 2))
        torch.testing.assert_close(out["agents", "info", "reward_separation"], torch.full((1, 2, 1), expected))


def test_obstacle_collision_cost_applies_inside_the_bare_rho_o_only():
    reward = RewardConfig(obstacle_margin=0.0, obstacle_collision_cost=0.3, r_obstacle=0.0)
    env = FlockingEnv(num_envs=1, config=FlockingConfig(scenario="static", n_robots=1, n_obstacles=1, reward=reward))
    env.reset()
    for gap, expected in [(0.2, 0.0), (0.08, 0.08 - 0.1 - 0.3)]:
        env.set_state(robot_pos=torch.tensor([[[0.0, 0.0]]]), robot_vel=torch.zeros(1, 1, 2),
                      obstacle_pos=torch.tensor([[[gap, 0.0]]]))
        out = step_with(env, torch.zeros(1, 1, 2))
        assert out["agents", "info", "reward_obstacle"].item() == pytest.approx(expected, abs=1e-6)


def test_wall_term_is_minus_the_speed_the_wall_removed():
    config = FlockingConfig(scenario="free", n_robots=1, dt=0.1)
    env = FlockingEnv(num_envs=1, config=config, seed=0)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[0.99, 0.0]]]), robot_vel=torch.tensor([[[1.5, 0.5]]]))
    out = step_with(env, torch.zeros(1, 1, 2))  # crosses x = 1: the wall zeroes v_x = 1.5, keeps v_y
    assert out["agents", "info", "reward_wall"].item() == pytest.approx(-1.5)
    out = step_with(env, torch.zeros(1, 1, 2))  # sliding along the wall: nothing removed
    assert out["agents", "info", "reward_wall"].item() == 0.0


def test_speed_term_penalises_only_the_speed_above_the_limit():
    config = FlockingConfig(scenario="free", n_robots=2, reward=RewardConfig(speed_limit=1.0))
    env = FlockingEnv(num_envs=1, config=config, seed=0)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[-0.5, 0.0], [0.5, 0.0]]]),
                  robot_vel=torch.tensor([[[0.6, 0.8], [1.2, 1.6]]]))  # speeds 1.0 and 2.0
    out = step_with(env, torch.zeros(1, 2, 2))
    torch.testing.assert_close(out["agents", "info", "reward_speed"], torch.tensor([[[0.0], [-1.0]]]))


def test_closest_approach_within_the_horizon():
    offsets = torch.tensor([[[[1.0], [0.5]]]])  # [N=1, K=1, 2, B=1]: the other is at (1, 0.5)
    towards = torch.tensor([[[[-2.0], [0.0]]]])  # ... and comes at 2 m/s along -x
    assert closest_approach(offsets, towards, 0.0).item() == pytest.approx(math.hypot(1.0, 0.5))
    assert closest_approach(offsets, towards, 0.25).item() == pytest.approx(math.hypot(0.5, 0.5))
    assert closest_approach(offsets, towards, 1.0).item() == pytest.approx(0.5)  # passes at t = 0.5 s
    assert closest_approach(offsets, -towards, 1.0).item() == pytest.approx(math.hypot(1.0, 0.5))  # moving away
    assert closest_approach(offsets, torch.zeros_like(offsets), 1.0).item() == pytest.approx(math.hypot(1.0, 0.5))


def test_obstacle_lookahead_penalises_an_approach_but_costs_collisions_on_the_true_distance():
    reward = RewardConfig(obstacle_margin=0.0, obstacle_collision_cost=0.3, r_obstacle=0.0, obstacle_lookahead=0.2)
    env = FlockingEnv(num_envs=1, config=FlockingConfig(scenario="static", n_robots=1, n_obstacles=1, reward=reward))
    env.reset()
    # after the step the robot is at x = 0.1, 0.2 from the obstacle, moving at 1 m/s towards it: in 0.2 s it
    # would be 0.0 away, so the linear part pays -(0.1 - 0) but no collision cost (the true gap is 0.2)
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0]]]), robot_vel=torch.tensor([[[1.0, 0.0]]]),
                  obstacle_pos=torch.tensor([[[0.3, 0.0]]]))
    out = step_with(env, torch.zeros(1, 1, 2))
    assert out["agents", "info", "reward_obstacle"].item() == pytest.approx(-0.1, abs=1e-6)
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0]]]), robot_vel=torch.tensor([[[-1.0, 0.0]]]),
                  obstacle_pos=torch.tensor([[[0.1, 0.0]]]))  # 0.2 away after the step and leaving: nothing
    out = step_with(env, torch.zeros(1, 1, 2))
    assert out["agents", "info", "reward_obstacle"].item() == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("key, value", [("speed_limit", 0.0), ("obstacle_lookahead", -0.1), ("w_speed", -1.0)])
def test_speed_and_lookahead_settings_are_validated(key, value):
    with pytest.raises(ValueError, match=key):
        FlockingConfig(reward=RewardConfig(**{key: value})).validate()


def test_reward_is_weighted_sum_of_terms():
    weights = RewardConfig(w_goal=1.5, w_separation=3.0, w_cohesion=0.7, w_obstacle=2.0, w_smooth=0.1,
                           w_consensus=0.3, w_wall=0.4, w_speed=0.6, speed_limit=0.5)
    env = FlockingEnv(num_envs=8, scenario="dynamic", seed=3, reward=weights)
    td = env.rollout(30)
    info = td["next", "agents", "info"]
    expected = (1.5 * info["reward_goal"] + 3.0 * info["reward_separation"] + 0.7 * info["reward_cohesion"]
                + 2.0 * info["reward_obstacle"] + 0.1 * info["reward_smooth"] + 0.3 * info["reward_consensus"]
                + 0.4 * info["reward_wall"] + 0.6 * info["reward_speed"])
    torch.testing.assert_close(td["next", "agents", "reward"], expected)


def test_obstacle_seen_only_through_a_neighbour():
    env = FlockingEnv(num_envs=1, scenario="static", seed=0, n_obstacles=1)
    env.reset()
    # robot 0 is 0.25 from the obstacle (< rho_p = 0.3); robot 1 is 0.4 away but 0.15 from robot 0
    # (a communication neighbour); robot 2 is far from everyone.
    env.set_state(
        robot_pos=torch.tensor([[[0.25, 0.0], [0.4, 0.0], [-0.8, -0.8]]]),
        obstacle_pos=torch.tensor([[[0.0, 0.0]]]),
    )
    td = env.set_state()
    obs = td["agents", "observation"][0]
    seen_flag = obs[:, -1]
    assert seen_flag.tolist() == [1.0, 1.0, 0.0]
    torch.testing.assert_close(obs[1, -5:-3], torch.tensor([-0.4, 0.0]))
    assert torch.all(obs[2, -5:] == 0)


def test_observation_layout():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0)
    env.reset()
    pos = torch.tensor([[[0.1, 0.2], [0.3, 0.5], [-0.2, 0.0]]])
    vel = torch.tensor([[[0.0, 1.0], [1.0, 0.0], [0.5, 0.5]]])
    td = env.set_state(robot_pos=pos, robot_vel=vel, target_pos=torch.tensor([[0.9, 0.9]]))
    obs = td["agents", "observation"][0, 0]
    expected = torch.tensor([0.1, 0.2, 0.0, 1.0, 0.8, 0.7, 0.2, 0.3, -0.3, -0.2, 1.0, -1.0, 0.5, -0.5])
    torch.testing.assert_close(obs, expected)


def test_nearest_obstacle_order_puts_the_perceived_nearest_first():
    env = FlockingEnv(num_envs=1, scenario="static", seed=0, n_obstacles=3, obstacle_order="nearest")
    env.reset()
    # robot 0: obstacle 2 at 0.1, obstacle 0 at 0.25, obstacle 1 unseen (0.9 away, and no neighbour near it)
    td = env.set_state(
        robot_pos=torch.tensor([[[0.0, 0.0], [-0.8, -0.8], [-0.8, 0.8]]]),
        obstacle_pos=torch.tensor([[[0.25, 0.0], [0.9, 0.0], [0.0, 0.1]]]),
    )
    blocks = td["agents", "observation"][0, 0, -15:].reshape(3, 5)
    torch.testing.assert_close(blocks[:, :2], torch.tensor([[0.0, 0.1], [0.25, 0.0], [0.0, 0.0]]))
    assert blocks[:, 4].tolist() == [1.0, 1.0, 0.0]


def test_nearest_order_permutes_the_index_order_blocks_per_robot():
    def observations(order):
        env = FlockingEnv(num_envs=16, scenario="dynamic", seed=3, obstacle_order=order)
        torch.manual_seed(0)
        return env.rollout(20, break_when_any_done=False)["next", "agents", "observation"]

    index, nearest = observations("index"), observations("nearest")
    torch.testing.assert_close(nearest[..., :14], index[..., :14])
    by_index, by_nearest = (o[..., 14:].unflatten(-1, (5, 5)) for o in (index, nearest))
    torch.testing.assert_close(by_nearest.sort(-2).values, by_index.sort(-2).values)
    assert bool(by_nearest[..., 4].any())  # some obstacles were perceived, so the check is not vacuous


@pytest.mark.parametrize("m", [0, 1, 2, 5, 7])
def test_nearest_first_slots_are_the_inverse_of_a_stable_sort(m):
    gen = torch.Generator().manual_seed(m)
    dist = (torch.rand(3, m, 500, generator=gen) * 4).round() / 4  # coarse values: many exact ties
    seen = torch.rand(3, m, 500, generator=gen) < 0.6
    key = torch.where(seen, dist, torch.inf)
    order = key.argsort(dim=1, stable=True)  # order[i, s, b]: the obstacle in slot s
    expected = torch.empty_like(order).scatter_(1, order, torch.arange(m).view(1, m, 1).expand_as(order))
    assert torch.equal(nearest_first(dist, seen), expected)


def test_place_in_slots_moves_each_block_to_its_slot():
    gen = torch.Generator().manual_seed(0)
    block = torch.randn(3, 5, 4, 64, generator=gen)
    slots = torch.rand(3, 5, 64, generator=gen).argsort(dim=1)  # a random permutation per robot and env
    placed = place_in_slots(block, slots)
    for i, k, b in [(0, 0, 0), (1, 3, 17), (2, 4, 63), (2, 1, 5)]:
        assert torch.equal(placed[i, slots[i, k, b], :, b], block[i, k, :, b])


@pytest.mark.integration
def test_compiled_place_in_slots_is_bit_identical():
    gen = torch.Generator().manual_seed(1)
    block = torch.randn(3, 5, 5, 128, generator=gen)
    slots = torch.rand(3, 5, 128, generator=gen).argsort(dim=1)
    assert torch.equal(torch.compile(place_in_slots, dynamic=False)(block, slots), place_in_slots(block, slots))


@pytest.mark.integration
def test_auto_compile_switches_after_the_eager_steps_and_a_second_env_reuses_the_kernel():
    from torch._dynamo.utils import counters

    policy = AutoCompile(min_envs=8, after_steps=3)

    def run(compile_kernel):
        env = FlockingEnv(num_envs=8, scenario="dynamic", seed=4, compile_kernel=compile_kernel,
                          auto_compile=policy)
        torch.manual_seed(0)
        return env, env.rollout(6, break_when_any_done=False)

    eager_env, eager = run(False)
    auto_env, auto = run(None)
    assert auto_env._stepper is not eager_env._stepper and auto_env._compile_at_step is None
    torch.testing.assert_close(auto["next", "agents", "observation"], eager["next", "agents", "observation"],
                               atol=1e-5, rtol=1e-5)
    assert torch.equal(auto["next", "agents", "observation"][:, :3], eager["next", "agents", "observation"][:, :3])
    graphs = counters["stats"]["unique_graphs"]
    twin, _ = run(None)  # same config and num_envs: compiled at once, from the cache
    assert twin._stepper is auto_env._stepper
    assert counters["stats"]["unique_graphs"] == graphs
    assert FlockingEnv(num_envs=4, scenario="dynamic", auto_compile=policy)._compile_at_step is None  # too small


def test_out_of_box_actions_are_bounded_alike_with_and_without_validation():
    action = torch.tensor([[[5.0, -1.0], [0.5, 0.5], [-30.0, 40.0]]])
    states = []
    for validate in (True, False):
        env = FlockingEnv(num_envs=1, scenario="free", seed=0, validate_actions=validate)
        env.reset()
        states.append(step_with(env, action)["state", "robot_vel"])
    assert torch.equal(states[0], states[1])


def test_start_positions_and_spawn_clearance():
    env = FlockingEnv(num_envs=256, scenario="dynamic", seed=1)
    td = env.reset()
    expected = torch.tensor([(-0.7, 0.7), (-0.7, 0.9), (-0.9, 0.7)])
    assert torch.equal(td["state", "robot_pos"], expected.expand(256, 3, 2))
    target = td["state", "target_pos"]
    assert bool(((target >= 0.8) & (target <= 1.0)).all())
    obstacles = td["state", "obstacle_pos"]
    assert bool((obstacles.abs() <= 1.0).all())
    assert torch.cdist(obstacles, expected.expand(256, 3, 2)).min() >= 0.15
    assert (obstacles - target.unsqueeze(1)).norm(dim=-1).min() >= 0.15
    speeds = td["state", "obstacle_vel"].abs()
    assert bool((speeds < 0.5).all()) and bool((speeds > 0).any())


@pytest.mark.parametrize("n_robots", [1, 2, 10, 64])
def test_lattice_start_for_other_team_sizes(n_robots):
    env = FlockingEnv(num_envs=2, scenario="static", seed=0, n_robots=n_robots)
    td = env.rollout(5)
    pos = td["state", "robot_pos"][0, 0]
    assert bool((pos.abs() <= 1.0).all())
    if n_robots > 1:
        dist = torch.cdist(pos, pos) + torch.eye(n_robots) * 10
        assert dist.min() >= env.config.rho_n
    assert td["agents", "observation"].shape[-1] == observation_dim(n_robots, 5)


def test_partial_reset_touches_only_masked_envs():
    env = FlockingEnv(num_envs=3, scenario="dynamic", seed=0)
    td = env.reset()
    for _ in range(10):
        td["agents", "action"] = torch.ones(3, 3, 2)
        td = env.step(td)["next"]
    before = td["state"].clone()
    reset = env.reset(td.set("_reset", torch.tensor([[False], [True], [False]])))
    for key in ("robot_pos", "robot_vel", "obstacle_pos", "obstacle_vel", "target_pos"):
        assert torch.equal(reset["state", key][[0, 2]], before[key][[0, 2]]), key
    assert torch.equal(reset["state", "robot_pos"][1], env._starts)
    assert reset["state", "step_count"].squeeze(-1).tolist() == [10, 0, 10]
    assert not torch.equal(reset["state", "target_pos"][1], before["target_pos"][1])


def test_rollout_without_break_resets_done_envs():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    td = env.rollout(130, break_when_any_done=False)
    steps = td["state", "step_count"][0, :, 0]
    assert steps[60].item() == 0 and steps[59].item() == 59 and steps[120].item() == 0


def test_earlier_outputs_are_not_changed_by_reset():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    td = env.reset()
    td["agents", "action"] = torch.ones(2, 3, 2)
    out = env.step(td)["next"]
    saved = out["state", "robot_pos"].clone()
    env.reset()
    assert torch.equal(out["state", "robot_pos"], saved)


def test_same_seed_same_rollout_and_different_seed_differs():
    def run(seed):
        env = FlockingEnv(num_envs=4, scenario="dynamic", seed=seed)
        torch.manual_seed(0)
        return env.rollout(60, break_when_any_done=False)

    a, b, c = run(7), run(7), run(8)
    assert torch.equal(a["next", "agents", "observation"], b["next", "agents", "observation"])
    assert not torch.equal(a["state", "target_pos"], c["state", "target_pos"])


def test_set_seed_reproduces_resets():
    env = FlockingEnv(num_envs=2, scenario="static", seed=0)
    env.set_seed(11)
    first = env.reset()["state", "obstacle_pos"].clone()
    env.set_seed(11)
    assert torch.equal(env.reset()["state", "obstacle_pos"], first)


def test_nan_action_raises_naming_envs():
    env = FlockingEnv(num_envs=3, scenario="free", seed=0)
    td = env.reset()
    action = torch.zeros(3, 3, 2)
    action[2, 1, 0] = float("nan")
    action[0, 0, 1] = float("inf")
    td["agents", "action"] = action
    with pytest.raises(ValueError, match=r"env\(s\) \[0, 2\]"):
        env.step(td)


def test_wrong_action_shape_raises():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    with pytest.raises(ValueError, match=r"shape \[2, 3, 2\]"):
        env._check_action(torch.zeros(2, 4, 2))


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"scenario": "maze"}, "unknown scenario 'maze'"),
        ({"robot_radius": -0.1}, "robot_radius"),
        ({"obstacle_radius": -1.0}, "obstacle_radius"),
        ({"rho_p": 0.1}, r"rho_p \(0.1\) must be > rho_o"),
        ({"n_robots": 0}, "n_robots"),
        ({"dt": 0.0}, "dt"),
        ({"obstacle_order": "closest"}, "unknown obstacle_order 'closest'"),
    ],
)
def test_bad_config_raises_naming_the_value(overrides, message):
    with pytest.raises(ValueError, match=message):
        FlockingEnv(num_envs=1, **overrides)


def test_unknown_option_and_bad_num_envs():
    with pytest.raises(TypeError, match="n_robot"):
        FlockingEnv(num_envs=1, n_robot=3)
    with pytest.raises(ValueError, match="num_envs"):
        FlockingEnv(num_envs=0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_runs_on_cuda():
    env = FlockingEnv(num_envs=8, scenario="dynamic", seed=0, device="cuda")
    td = env.rollout(10)
    assert td.device.type == "cuda"
    check_env_specs(env)


@pytest.mark.integration
@pytest.mark.parametrize("obstacle_order", ["index", "nearest"])
def test_compiled_kernel_matches_eager(obstacle_order):
    def run(compile_kernel):
        env = FlockingEnv(num_envs=4, scenario="dynamic", seed=2, compile_kernel=compile_kernel,
                          obstacle_order=obstacle_order)
        torch.manual_seed(0)
        return env.rollout(70, break_when_any_done=False)

    eager, compiled = run(False), run(True)
    torch.testing.assert_close(compiled["next", "agents", "observation"], eager["next", "agents", "observation"],
                               atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(compiled["next", "agents", "reward"], eager["next", "agents", "reward"],
                               atol=1e-3, rtol=1e-3)



def test_from_dict_names_an_unknown_key():
    with pytest.raises(ValueError, match=r"unknown env config key\(s\) \['reward.w_gaol'\]"):
        FlockingConfig.from_dict({"scenario": "free", "reward": {"w_gaol": 1.0}})
    with pytest.raises(ValueError, match=r"unknown env config key\(s\) \['n_robot'\]"):
        FlockingConfig.from_dict({"scenario": "free", "n_robot": 3})


def test_multi_agent_dialect_matches_vmas_env():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0, n_robots=4)
    assert env.n_agents == 4
    assert env.agent_names == ["robot_0", "robot_1", "robot_2", "robot_3"]
    assert env.group_map == {"agents": ["robot_0", "robot_1", "robot_2", "robot_3"]}
    assert env.full_action_spec_unbatched["agents", "action"].shape == (4, 2)


def test_continuous_actions_keyword_is_accepted_and_false_is_refused():
    assert FlockingEnv(num_envs=1, scenario="free", continuous_actions=True).n_agents == 3
    with pytest.raises(ValueError, match="continuous_actions=False"):
        FlockingEnv(num_envs=1, scenario="free", continuous_actions=False)


def test_step_before_reset_raises():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.rand_step()


def test_partial_first_reset_still_counts_as_not_started():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]))
    with pytest.raises(RuntimeError, match="call reset"):
        env.rand_step()
    env.reset()
    env.rand_step()


def _one_robot_at_rest() -> FlockingEnv:
    env = FlockingEnv(num_envs=1, scenario="free", seed=0, n_robots=1)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[0.0, 0.0]]]), robot_vel=torch.zeros(1, 1, 2))
    return env


def test_float64_action_beyond_float32_range_is_clipped_not_nan():
    env = _one_robot_at_rest()
    # 1e39 is finite in float64 but inf in float32: it must become the full force F = 2 along (3, 4) / 5.
    out = step_with(env, torch.tensor([[[3e39, 4e39]]], dtype=torch.float64))
    vel = out["state", "robot_vel"][0, 0]
    assert torch.isfinite(out["agents", "observation"]).all()
    torch.testing.assert_close(vel, torch.tensor([2.0 * 0.6, 2.0 * 0.8]) * 0.1)  # F/m * dt along (0.6, 0.8)


@pytest.mark.parametrize("force", [2.5e38, 3.4e38])
def test_huge_float32_force_gives_the_full_clipped_force(force):
    env = _one_robot_at_rest()
    # the norm of (force, force) overflows float32; the clip must still give norm F = 2 along (1, 1) / sqrt(2)
    out = step_with(env, torch.tensor([[[force, force]]]))
    expected = 2.0 / math.sqrt(2.0) * 0.1
    torch.testing.assert_close(out["state", "robot_vel"][0, 0], torch.tensor([expected, expected]))


def test_in_box_actions_pass_unchanged():
    env = _one_robot_at_rest()
    out = step_with(env, torch.tensor([[[0.3, -1.1]]]))  # |a| < 2: no clip, v = a * dt
    torch.testing.assert_close(out["state", "robot_vel"][0, 0], torch.tensor([0.03, -0.11]))


def test_non_finite_action_error_names_the_value_and_robot():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    td = env.reset()
    action = torch.zeros(2, 3, 2)
    action[1, 2, 1] = float("-inf")
    td["agents", "action"] = action
    with pytest.raises(ValueError, match=r"action -inf for robot 2 in env 1"):
        env.step(td)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("key, shape", [("robot_pos", (1, 3, 2)), ("obstacle_vel", (1, 5, 2)), ("target_pos", (1, 2))])
def test_set_state_rejects_non_finite_values_naming_the_key(key, shape, bad):
    env = FlockingEnv(num_envs=1, scenario="static", seed=0)
    env.reset()
    before = env.set_state()["state", "robot_vel"]
    value = torch.zeros(shape)
    value.view(-1)[1] = bad
    with pytest.raises(ValueError, match=rf"state '{key}' must be finite, got {bad}"):
        env.set_state(robot_vel=torch.full((1, 3, 2), 0.1), **{key: value})
    assert torch.equal(env.set_state()["state", "robot_vel"], before)  # the valid key was not assigned either


def test_set_state_rejects_a_float64_value_that_overflows_float32():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0, n_robots=1)
    env.reset()
    with pytest.raises(ValueError, match="state 'robot_vel' must be finite, got inf"):
        env.set_state(robot_vel=torch.tensor([[[1e39, 0.0]]], dtype=torch.float64))


def test_set_state_rejects_a_nan_step_count():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0)
    env.reset()
    with pytest.raises(ValueError, match="state 'step_count' must be finite, got nan"):
        env.set_state(step_count=torch.tensor([[float("nan")]]))
