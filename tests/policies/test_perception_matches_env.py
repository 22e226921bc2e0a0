"""The controller and the plots perceive with the env's own shared-perception rule."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.policies import OlfatiSaberController, olfati_saber, perceived_obstacles

EPISODES = 256


def _random_states(env: FlockingEnv, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Robots scattered around a random point (so that some talk to each other), obstacles anywhere nearby."""
    gen = torch.Generator().manual_seed(seed)
    n, m = env.config.n_robots, env.config.num_obstacles
    centre = torch.rand(EPISODES, 1, 2, generator=gen) * 1.2 - 0.6
    robots = centre + (torch.rand(EPISODES, n, 2, generator=gen) - 0.5) * 0.5
    obstacles = centre + (torch.rand(EPISODES, m, 2, generator=gen) - 0.5) * 1.2
    return robots, obstacles


def _reference_seen(robots: np.ndarray, obstacles: np.ndarray, rho_c: float, rho_p: float) -> np.ndarray:
    """``[B, N, M]``: robot i knows obstacle k when some robot j (i itself included) within ρ_c of i is within
    ρ_p of k, by explicit loops."""
    b, n, m = robots.shape[0], robots.shape[1], obstacles.shape[1]
    seen = np.zeros((b, n, m), dtype=bool)
    for e in range(b):
        for i in range(n):
            for k in range(m):
                seen[e, i, k] = any(
                    np.linalg.norm(robots[e, j] - robots[e, i]) <= rho_c
                    and np.linalg.norm(obstacles[e, k] - robots[e, j]) <= rho_p
                    for j in range(n)
                )
    return seen


@pytest.mark.parametrize("seed", [0, 1])
def test_perceived_set_is_the_observation_seen_flags(seed):
    env = FlockingEnv(num_envs=EPISODES, config=FlockingConfig(scenario="dynamic", obstacle_order="index"), seed=seed)
    env.reset()
    robots, obstacles = _random_states(env, seed)
    td = env.set_state(robot_pos=robots, obstacle_pos=obstacles)
    n, m = env.config.n_robots, env.config.num_obstacles
    # per robot: own pos, vel, target offset (6), the others' offsets and velocities (4 (N-1)), then per obstacle
    # its offset, velocity and seen flag (5): the flag of obstacle k is the last of its 5
    flags_at = 6 + 4 * (n - 1) + 5 * torch.arange(m) + 4
    observed = td["agents", "observation"][..., flags_at] > 0.5
    perceived = perceived_obstacles(td["state", "robot_pos"], td["state", "obstacle_pos"], env.config.rho_c,
                                    env.config.rho_p)
    assert perceived.shape == (EPISODES, n, m)
    assert torch.equal(perceived, observed)
    reference = _reference_seen(td["state", "robot_pos"].double().numpy(), td["state", "obstacle_pos"].double().numpy(),
                                env.config.rho_c, env.config.rho_p)
    np.testing.assert_array_equal(perceived.numpy(), reference)
    # the states exercise both outcomes and the shared (relayed, not sensed) case
    direct = torch.cdist(td["state", "robot_pos"], td["state", "obstacle_pos"]) <= env.config.rho_p
    assert perceived.any() and not perceived.all() and (perceived & ~direct).any()


def test_controller_forces_are_those_of_the_reference_perception(monkeypatch):
    env = FlockingEnv(num_envs=EPISODES, scenario="static", seed=3)
    env.reset()
    robots, obstacles = _random_states(env, 3)
    td = env.set_state(robot_pos=robots, obstacle_pos=obstacles)
    policy = OlfatiSaberController(env.config)
    forces = policy(td.clone())["agents", "action"]

    def reference(robot_pos, obstacle_pos, rho_c, rho_p):
        seen = _reference_seen(robot_pos.double().numpy(), obstacle_pos.double().numpy(), rho_c, rho_p)
        return torch.from_numpy(seen)

    monkeypatch.setattr(olfati_saber, "perceived_obstacles", reference)
    torch.testing.assert_close(policy(td.clone())["agents", "action"], forces, rtol=0, atol=0)


def test_perception_without_obstacles_or_batch():
    assert perceived_obstacles(torch.zeros(4, 3, 2), torch.zeros(4, 0, 2), 0.2, 0.3).shape == (4, 3, 0)
    assert perceived_obstacles(torch.zeros(3, 2), torch.ones(2, 2), 0.2, 0.3).tolist() == [[False, False]] * 3


def test_perception_names_mismatched_shapes():
    with pytest.raises(ValueError, match=r"\[4, 3, 2\] and \[5, 2, 2\]"):
        perceived_obstacles(torch.zeros(4, 3, 2), torch.zeros(5, 2, 2), 0.2, 0.3)
