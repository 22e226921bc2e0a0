"""The baselines on the real env (FlockingEnv): the controller must solve the free scenario."""
import pytest
import torch

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.metrics import episode_metrics
from flock_torchrl.policies import OlfatiSaberController, RandomPolicy


def test_controller_rollout_matches_the_action_spec():
    env = FlockingEnv(num_envs=3, scenario="static", seed=0)
    td = env.rollout(5, OlfatiSaberController(env.config), break_when_any_done=False)
    action = td["agents", "action"]
    assert action.shape == (3, 5, env.config.n_robots, 2)
    assert env.full_action_spec["agents", "action"].is_in(action[:, 0])


def test_random_policy_rollout():
    env = FlockingEnv(num_envs=3, scenario="free", seed=0)
    td = env.rollout(5, RandomPolicy(env.full_action_spec, generator=torch.Generator().manual_seed(0)))
    assert td["agents", "action"].abs().max() <= env.config.max_force


@pytest.mark.integration
def test_controller_succeeds_on_free_scenario():
    env = FlockingEnv(num_envs=64, scenario="free", seed=123)
    with torch.no_grad():
        rollout = env.rollout(env.config.max_steps, OlfatiSaberController(env.config), break_when_any_done=False)
    metrics = episode_metrics(rollout, env.config)
    assert metrics["success"] >= 0.9
    assert metrics["ccbrr"] <= 0.5
    assert metrics["connectivity"] >= 0.95


@pytest.mark.integration
def test_controller_beats_random_on_static_scenario():
    env = FlockingEnv(num_envs=64, scenario="static", seed=123)
    with torch.no_grad():
        ours = episode_metrics(env.rollout(60, OlfatiSaberController(env.config), break_when_any_done=False), env.config)
        env.set_seed(123)
        rand = RandomPolicy(env.full_action_spec, generator=torch.Generator().manual_seed(0))
        theirs = episode_metrics(env.rollout(60, rand, break_when_any_done=False), env.config)
    assert ours["success"] >= 0.9 > theirs["success"]
    assert ours["mdbrt"] < theirs["mdbrt"]
