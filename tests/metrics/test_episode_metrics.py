"""episode_metrics on hand-built rollouts with known positions."""
import json
import math

import pytest
import torch
from tensordict import TensorDict

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.metrics import episode_metrics, is_connected

CONFIG = FlockingConfig(scenario="static")  # ρ_n = ρ_o = 0.1, ρ_c = 0.2, ρ_g = 0.125


def _rollout(robot_pos, obstacle_pos, target, reward=None, done=None):
    """A [B, T] rollout whose ("next", "state") holds the given positions."""
    robot_pos = torch.tensor(robot_pos, dtype=torch.float32)
    b, t = robot_pos.shape[:2]
    nxt = {
        "state": {
            "robot_pos": robot_pos,
            "obstacle_pos": torch.tensor(obstacle_pos, dtype=torch.float32),
            "target_pos": torch.tensor(target, dtype=torch.float32).expand(b, t, 2).clone(),
        }
    }
    if reward is not None:
        nxt["agents"] = TensorDict({"reward": torch.tensor(reward, dtype=torch.float32)}, batch_size=[b, t, robot_pos.shape[2]])
    if done is not None:
        nxt["done"] = torch.tensor(done, dtype=torch.bool).reshape(b, t, 1)
    return TensorDict({"next": nxt}, batch_size=[b, t])


# Env 0, two steps (hand-computed in the comments), target at the origin.
# t0: robots (0,0) (0.05,0) (0.3,0): pairs 0.05*, 0.3, 0.25 -> 1 collision; obstacle (0,0.08): robot 0 at 0.08*,
#     robot 1 at 0.0943*, robot 2 at 0.31 -> 2 collisions; only edge 0-1 -> disconnected.
# t1: robots (0,0) (0.15,0) (0.3,0): a chain 0-1-2 (0-2 is 0.3 > ρ_c) -> connected; obstacle far away.
ROBOTS_A = [[[0.0, 0.0], [0.05, 0.0], [0.3, 0.0]], [[0.0, 0.0], [0.15, 0.0], [0.3, 0.0]]]
OBSTACLE_A = [[[0.0, 0.08]], [[1.0, 1.0]]]
# Env 1: everyone within ρ_g of the target at the last step -> success.
ROBOTS_B = [[[0.5, 0.5], [0.6, 0.5], [0.5, 0.6]], [[0.0, 0.0], [0.1, 0.0], [0.0, 0.12]]]
OBSTACLE_B = [[[-1.0, -1.0]], [[-1.0, -1.0]]]
REWARD = [[[[1.0], [2.0], [3.0]], [[0.0], [0.0], [3.0]]], [[[0.0], [0.0], [0.0]], [[1.0], [1.0], [1.0]]]]


@pytest.fixture
def rollout():
    return _rollout([ROBOTS_A, ROBOTS_B], [OBSTACLE_A, OBSTACLE_B], [0.0, 0.0], reward=REWARD)


def test_hand_computed_per_episode_values(rollout):
    m = episode_metrics(rollout, CONFIG, reduce=False)
    assert m["ccbrr"].tolist() == [1.0, 0.0]
    assert m["ccbro"].tolist() == [2.0, 0.0]
    torch.testing.assert_close(m["mdbrt"][0], torch.tensor(((0.05 + 0.3) / 3 + (0.15 + 0.3) / 3) / 2))
    torch.testing.assert_close(m["mdbrr"][0], torch.tensor(0.2))
    assert m["connectivity"].tolist() == [0.5, 1.0]
    assert m["success"].tolist() == [0.0, 1.0]
    torch.testing.assert_close(m["episode_return"], torch.tensor([3.0, 1.0]))
    torch.testing.assert_close(m["episode_return_per_robot"], torch.tensor([[1.0, 2.0, 6.0], [1.0, 1.0, 1.0]]))
    assert m["episode_length"].tolist() == [2.0, 2.0]
    # env 1, t0: pairs 0.1, 0.1, √0.02; t1: 0.1, 0.12, √0.0244
    expected = ((0.2 + math.sqrt(0.02)) / 3 + (0.22 + math.sqrt(0.0244)) / 3) / 2
    torch.testing.assert_close(m["mdbrr"][1], torch.tensor(expected))


def test_reduced_is_json_ready_means(rollout):
    m = episode_metrics(rollout, CONFIG)
    assert m["ccbrr"] == 0.5 and m["ccbro"] == 1.0 and m["success"] == 0.5 and m["connectivity"] == 0.75
    assert m["episodes"] == 2
    assert m["episode_return_per_robot"] == pytest.approx([1.0, 1.5, 3.5])
    json.dumps(m)
    assert all(isinstance(v, float) for k, v in m.items() if k not in ("episodes", "episode_return_per_robot"))


def test_single_env_rollout_is_accepted(rollout):
    single = episode_metrics(rollout[0], CONFIG, reduce=False)
    assert single["ccbrr"].tolist() == [1.0]


def test_success_threshold_is_inclusive():
    # last-step distance exactly ρ_g (0.125 is exact in binary floating point)
    m = episode_metrics(_rollout([[[[0.125, 0.0]]]], [[[[1.0, 1.0]]]], [0.0, 0.0]), CONFIG, reduce=False)
    assert m["success"].tolist() == [1.0]
    m = episode_metrics(_rollout([[[[0.126, 0.0]]]], [[[[1.0, 1.0]]]], [0.0, 0.0]), CONFIG, reduce=False)
    assert m["success"].tolist() == [0.0]


def test_single_robot_has_zero_mdbrr_and_is_connected():
    m = episode_metrics(_rollout([[[[0.3, 0.4]], [[0.0, 0.1]]]], [[[[1.0, 1.0]], [[1.0, 1.0]]]], [0.0, 0.0]), CONFIG, reduce=False)
    assert m["mdbrr"].tolist() == [0.0]
    assert m["connectivity"].tolist() == [1.0]
    torch.testing.assert_close(m["mdbrt"], torch.tensor([(0.5 + 0.1) / 2]))


def test_no_obstacles_gives_zero_ccbro():
    robots = [[[[0.0, 0.0], [0.5, 0.0]]]]
    td = _rollout(robots, torch.zeros(1, 1, 0, 2).tolist(), [0.0, 0.0])
    td["next", "state", "obstacle_pos"] = torch.zeros(1, 1, 0, 2)
    assert episode_metrics(td, CONFIG, reduce=False)["ccbro"].tolist() == [0.0]


def test_steps_after_the_first_done_are_ignored():
    # 3 steps, done after step 1 (index 1); step 2 would be a new episode with a collision
    robots = [[[[0.0, 0.0], [0.5, 0.0]], [[0.0, 0.0], [0.5, 0.0]], [[0.0, 0.0], [0.01, 0.0]]]]
    obstacles = [[[[1.0, 1.0]]] * 3]
    td = _rollout(robots, obstacles, [0.0, 0.0], done=[[False, True, False]])
    m = episode_metrics(td, CONFIG, reduce=False)
    assert m["ccbrr"].tolist() == [0.0]
    assert m["episode_length"].tolist() == [2.0]
    torch.testing.assert_close(m["mdbrt"], torch.tensor([0.25]))


def test_four_robots_each_with_a_neighbour_can_still_be_disconnected():
    two_pairs = torch.tensor([[0.0, 0.0], [0.12, 0.0], [0.6, 0.0], [0.72, 0.0]])
    chain = torch.tensor([[0.0, 0.0], [0.19, 0.0], [0.38, 0.0], [0.57, 0.0]])  # 0 to 3 needs three hops
    td = _rollout([[two_pairs.tolist(), chain.tolist()]], [[[[1.0, 1.0]], [[1.0, 1.0]]]], [0.0, 0.0])
    m = episode_metrics(td, CONFIG, reduce=False)
    assert m["connectivity"].tolist() == [0.5]
    assert m["ccbrr"].tolist() == [0.0]  # 0.12 apart is not closer than ρ_n


@pytest.mark.parametrize("n", [1, 2, 5, 9, 17])
def test_is_connected_on_chains_and_broken_chains(n):
    adjacency = torch.zeros(n, n, dtype=torch.bool)
    idx = torch.arange(n - 1)
    adjacency[idx, idx + 1] = True
    adjacency[idx + 1, idx] = True
    assert bool(is_connected(adjacency))
    if n > 2:
        broken = adjacency.clone()
        k = n // 2
        broken[k - 1, k] = broken[k, k - 1] = False
        assert not bool(is_connected(broken))


def test_errors():
    with pytest.raises(TypeError, match="TensorDict"):
        episode_metrics({"a": 1}, CONFIG)
    with pytest.raises(TypeError, match="FlockingConfig"):
        episode_metrics(TensorDict({}, batch_size=[1, 2]), {"rho_n": 0.1})
    with pytest.raises(KeyError, match="robot_pos"):
        episode_metrics(TensorDict({}, batch_size=[1, 2]), CONFIG)
    with pytest.raises(ValueError, match="batch"):
        episode_metrics(TensorDict({}, batch_size=[1, 2, 3]), CONFIG)
