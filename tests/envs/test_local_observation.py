"""env.observed_neighbours: each robot observes its K nearest others, and the observation's size does not grow with N."""
import numpy as np
import pytest
import torch

from flock_torchrl.envs import FlockingConfig, FlockingEnv
from flock_torchrl.envs.perception import observation_dim


def reference_slots(pos: np.ndarray, vel: np.ndarray, robot: int, k: int) -> np.ndarray:
    """Robot ``robot``'s K slots written out by hand: sort the others by distance, take K, pad with zeros."""
    order = sorted((float(np.hypot(*(pos[j] - pos[robot]))), j) for j in range(len(pos)) if j != robot)
    slots = np.zeros((k, 5), np.float32)
    for slot, (_, j) in enumerate(order[:k]):
        slots[slot] = [*(pos[j] - pos[robot]), *(vel[j] - vel[robot]), 1.0]
    return slots


@pytest.mark.parametrize("n_robots, k", [(1, 3), (3, 4), (6, 4), (10, 6), (20, 6)])
def test_every_robot_observes_its_k_nearest_others_nearest_first(n_robots: int, k: int) -> None:
    env = FlockingEnv(num_envs=3, scenario="dynamic", n_robots=n_robots, seed=11, observed_neighbours=k)
    td = env.rollout(15, break_when_any_done=False)
    obs, state = td["next", "agents", "observation"], td["next", "state"]
    assert obs.shape[-1] == 6 + 5 * k + 5 * 5
    for b in range(3):
        for t in (0, 14):
            pos, vel = state["robot_pos"][b, t].double().numpy(), state["robot_vel"][b, t].double().numpy()
            for i in range(n_robots):
                got = obs[b, t, i, 6 : 6 + 5 * k].reshape(k, 5).numpy()
                np.testing.assert_allclose(got, reference_slots(pos, vel, i, k), atol=1e-6)


def test_the_rest_of_the_observation_is_the_full_layouts() -> None:
    full = FlockingEnv(num_envs=4, scenario="static", n_robots=6, seed=3)
    local = FlockingEnv(num_envs=4, scenario="static", n_robots=6, seed=3, observed_neighbours=2)
    a, b = full.reset(), local.reset()
    torch.testing.assert_close(a["agents", "observation"][..., :6], b["agents", "observation"][..., :6])
    torch.testing.assert_close(a["agents", "observation"][..., 6 + 4 * 5 :], b["agents", "observation"][..., 6 + 5 * 2 :])


def test_the_observation_size_is_the_same_for_every_flock_size() -> None:
    sizes = {FlockingEnv(num_envs=1, n_robots=n, observed_neighbours=6).observation_spec["agents", "observation"].shape[-1]
             for n in (2, 6, 20, 50)}
    assert sizes == {observation_dim(3, 5, 6)} == {6 + 30 + 25}


@pytest.mark.parametrize("value", [0, -2, 1.5, True, "six"])
def test_a_bad_observed_neighbours_names_the_key(value) -> None:
    with pytest.raises(ValueError, match="observed_neighbours"):
        FlockingConfig(observed_neighbours=value).validate()


def test_the_local_observation_passes_torchrl_and_pettingzoo_checks() -> None:
    from pettingzoo.test import parallel_api_test
    from torchrl.envs.utils import check_env_specs

    from flock_torchrl.envs import FlockingParallelEnv

    check_env_specs(FlockingEnv(num_envs=4, scenario="dynamic", n_robots=10, seed=0, observed_neighbours=6))
    view = FlockingParallelEnv(scenario="static", seed=0, n_robots=8, observed_neighbours=4)
    parallel_api_test(view, num_cycles=70)
    assert view.observation_space(view.possible_agents[0]).shape == (6 + 5 * 4 + 5 * 5,)
