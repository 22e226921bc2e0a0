"""The NumPy observation a robot builds from its own measurements is the env's observation of that robot."""
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.build import make_env
from flock_torchrl.checkpoint import load_checkpoint
from flock_torchrl.deploy.observation import robot_observation
from flock_torchrl.evaluation import load_policy, resolve_checkpoint


# nearest-first obstacle slots (the default), the index order (static_maddpg), moving obstacles, six robots
@pytest.mark.parametrize("name", ["static_per_maddpg", "static_maddpg", "dynamic_per_maddpg", "static_per_maddpg_n6"])
def test_it_equals_the_envs_observation_of_every_robot(name):
    payload = load_checkpoint(resolve_checkpoint(f"pretrained:{name}"))
    cfg = OmegaConf.create(payload["config"]["env"])
    order = cfg.obstacle_order
    env = make_env(cfg, num_envs=6, seed=7070, device="cpu")
    policy = load_policy(payload, env)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.config.max_steps, policy, break_when_any_done=False)
    state, observation = rollout["next", "state"], rollout["next", "agents", "observation"].numpy()
    rows = 0
    for b in range(rollout.shape[0]):
        for t in range(0, rollout.shape[1], 3):
            for i in range(env.config.n_robots):
                ours = robot_observation(
                    i, state["robot_pos"][b, t].numpy(), state["robot_vel"][b, t].numpy(),
                    state["target_pos"][b, t].numpy(), state["obstacle_pos"][b, t].numpy(),
                    state["obstacle_vel"][b, t].numpy(), env.config.rho_c, env.config.rho_p,
                    nearest_first=order == "nearest")
                np.testing.assert_allclose(ours, observation[b, t, i], rtol=0, atol=1e-6)
                rows += 1
    assert rows >= 6 * 20 * 3
    seen_flags = observation[..., 6 + 4 * (env.config.n_robots - 1) + 4::5]
    if env.config.num_obstacles:  # the episodes exercise perception: some obstacles seen, some not
        assert 0 < seen_flags.mean() < 1
