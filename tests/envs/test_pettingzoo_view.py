"""The PettingZoo view runs the same simulator and passes PettingZoo's and TorchRL's checks."""
import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test
from pettingzoo.test.seed_test import parallel_seed_test
from pettingzoo.test.state_test import test_parallel_env as pettingzoo_state_check
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import MarlGroupMapType, check_env_specs

from flock_torchrl.envs import REWARD_TERM_KEYS, FlockingEnv, FlockingParallelEnv
from flock_torchrl.envs.pettingzoo_env import STATE_LAYOUT


@pytest.mark.parametrize("scenario", ["free", "static", "dynamic"])
def test_parallel_api(scenario):
    parallel_api_test(FlockingParallelEnv(scenario=scenario, seed=0, render_mode="rgb_array"), num_cycles=130)
    pettingzoo_state_check(FlockingParallelEnv(scenario=scenario))
    parallel_seed_test(lambda: FlockingParallelEnv(scenario=scenario))


def test_matches_the_torchrl_env_step_for_step():
    pz = FlockingParallelEnv(scenario="dynamic", seed=5)
    env = FlockingEnv(num_envs=1, scenario="dynamic", seed=5)
    obs, _ = pz.reset()
    td = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(60):
        actions = {agent: rng.uniform(-2, 2, size=2).astype(np.float32) for agent in pz.agents}
        obs, rewards, _, truncations, _ = pz.step(actions)
        td["agents", "action"] = torch.as_tensor(np.stack([actions[a] for a in sorted(actions)])).unsqueeze(0)
        out = env.step(td)["next"]
        td = out
        np.testing.assert_allclose(obs["robot_1"], out["agents", "observation"][0, 1].numpy())
        assert rewards["robot_2"] == pytest.approx(out["agents", "reward"][0, 2, 0].item())
    assert all(truncations.values()) and pz.agents == []


def test_torchrl_pettingzoo_wrapper_rolls_it_out():
    env = PettingZooWrapper(env=FlockingParallelEnv(scenario="static", seed=0), use_mask=False)
    td = env.rollout(60)
    group = next(iter(env.group_map))
    assert td[group, "observation"].shape == (60, 3, 39)
    assert td["next", group, "reward"].shape == (60, 3, 1)


def test_missing_action_is_rejected():
    pz = FlockingParallelEnv(scenario="free", seed=0)
    pz.reset()
    with pytest.raises(ValueError, match="robot_2"):
        pz.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2)})


def _twin(scenario="dynamic", seed=5, **overrides):
    """A PettingZoo view and a one-env TorchRL env that start from the same episode."""
    pz = FlockingParallelEnv(scenario=scenario, seed=seed, render_mode="rgb_array", **overrides)
    env = FlockingEnv(num_envs=1, scenario=scenario, seed=seed, **overrides)
    return pz, env


def _torchrl_step(env, td, actions):
    td["agents", "action"] = torch.stack([torch.as_tensor(actions[a]) for a in env.agent_names]).unsqueeze(0)
    return env.step(td)["next"]


def test_state_is_the_torchrl_state_flattened():
    pz, env = _twin()
    pz.reset()
    td = env.reset()
    rng = np.random.default_rng(1)
    for _ in range(60):
        expected = np.concatenate([td["state", key][0].numpy().astype(np.float32).ravel() for key in STATE_LAYOUT])
        np.testing.assert_array_equal(pz.state(), expected)
        assert pz.state().shape == pz.state_space.shape and pz.state_space.contains(pz.state())
        actions = {agent: rng.uniform(-2, 2, size=2).astype(np.float32) for agent in pz.agents}
        pz.step(actions)
        td = _torchrl_step(env, td, actions)


def test_state_layout_sizes():
    pz = FlockingParallelEnv(scenario="static", seed=0, n_robots=4, n_obstacles=2)
    pz.reset()
    # 4 robots x (pos, vel) + 2 obstacles x (pos, vel) + target + step count
    assert pz.state_space.shape == (4 * 4 + 2 * 4 + 2 + 1,)


def test_infos_carry_the_reward_terms_at_reset_and_every_step():
    pz, env = _twin()
    _, infos = pz.reset()
    td = env.reset()
    assert all(infos[agent] == {key: 0.0 for key in REWARD_TERM_KEYS} for agent in pz.possible_agents)
    rng = np.random.default_rng(2)
    for _ in range(5):
        actions = {agent: rng.uniform(-2, 2, size=2).astype(np.float32) for agent in pz.agents}
        _, _, _, _, infos = pz.step(actions)
        td = _torchrl_step(env, td, actions)
        for i, agent in enumerate(pz.possible_agents):
            assert set(infos[agent]) == set(REWARD_TERM_KEYS)
            for key in REWARD_TERM_KEYS:
                assert infos[agent][key] == pytest.approx(td["agents", "info", key][0, i, 0].item())


def test_render_is_the_torchrl_frame():
    pz, env = _twin()
    pz.reset()
    env.reset()
    np.testing.assert_array_equal(pz.render(), env.render(mode="rgb_array"))
    actions = {agent: np.array([1.0, -0.5], dtype=np.float32) for agent in pz.agents}
    pz.step(actions)
    env.step(env.set_state().set(("agents", "action"), torch.tensor([[[1.0, -0.5]] * 3])))
    frame = pz.render()
    assert frame.shape == (320, 320, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, env.render())


def test_render_without_a_render_mode_returns_none_and_bad_modes_are_named():
    pz = FlockingParallelEnv(scenario="free", seed=0)
    pz.reset()
    assert pz.render() is None
    with pytest.raises(ValueError, match="unsupported render_mode 'human'"):
        FlockingParallelEnv(scenario="free", render_mode="human")


@pytest.mark.parametrize(
    "action",
    [
        np.array([3.0, 4.0], dtype=np.float32),  # outside the Box: clipped to norm 2
        np.array([3e39, -4e39], dtype=np.float64),  # beyond float32: clipped, not turned into inf
        np.array([3.0e38, 3.0e38], dtype=np.float32),  # its norm overflows float32: still the full force
    ],
)
def test_out_of_box_actions_are_handled_as_the_torchrl_env_handles_them(action):
    pz, env = _twin()
    pz.reset()
    td = env.reset()
    actions = {agent: action for agent in pz.agents}
    obs, *_ = pz.step(actions)
    out = _torchrl_step(env, td, actions)
    assert np.isfinite(obs["robot_0"]).all()
    np.testing.assert_array_equal(obs["robot_0"], out["agents", "observation"][0, 0].numpy())
    speed = np.linalg.norm(pz.state_tensors["robot_vel"][0].numpy())
    assert speed == pytest.approx(2.0 * 0.1, rel=1e-5)  # F/m * dt with F = 2


def test_non_finite_action_raises_the_torchrl_error():
    pz = FlockingParallelEnv(scenario="free", seed=0)
    pz.reset()
    actions = {agent: np.zeros(2, dtype=np.float32) for agent in pz.agents}
    actions["robot_1"] = np.array([0.0, np.nan], dtype=np.float32)
    with pytest.raises(ValueError, match="action nan for robot 1 in env 0"):
        pz.step(actions)


def test_malformed_action_names_the_agent():
    pz = FlockingParallelEnv(scenario="free", seed=0)
    pz.reset()
    actions = {agent: np.zeros(2, dtype=np.float32) for agent in pz.agents}
    actions["robot_2"] = np.zeros(3)
    with pytest.raises(ValueError, match="action of robot_2 must be 2 numbers"):
        pz.step(actions)


def test_torchrl_wrapper_exposes_reward_terms_and_state():
    pz = FlockingParallelEnv(scenario="static", seed=0)
    env = PettingZooWrapper(env=pz, return_state=True, group_map=MarlGroupMapType.ALL_IN_ONE_GROUP)
    check_env_specs(env)
    for key in REWARD_TERM_KEYS:
        assert ("agents", "info", key) in env.observation_spec.keys(True, True)
    td = env.rollout(60)
    assert td["next", "state"].shape == (60, pz.state_space.shape[0])
    goal = td["next", "agents", "info", "reward_goal"]
    assert goal.shape == (60, 3) and bool((goal != 0).any())
