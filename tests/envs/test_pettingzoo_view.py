"""The PettingZoo view runs the same simulator and passes PettingZoo's and TorchRL's checks."""
import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from flock_torchrl.envs import FlockingEnv, FlockingParallelEnv


@pytest.mark.parametrize("scenario", ["free", "static", "dynamic"])
def test_parallel_api(scenario):
    parallel_api_test(FlockingParallelEnv(scenario=scenario, seed=0), num_cycles=130)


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
