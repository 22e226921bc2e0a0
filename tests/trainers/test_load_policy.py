"""load_policy refuses an env whose observation layout differs from the checkpoint's."""
import pytest

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.evaluate import load_policy, resolve_checkpoint
from flock_torchrl.trainers.checkpoint import CheckpointError, load_checkpoint


def test_a_checkpoint_without_obstacle_order_loads_into_an_index_env_only():
    payload = load_checkpoint(resolve_checkpoint("pretrained:static_maddpg"))
    payload["config"]["env"].pop("obstacle_order", None)  # as written before the option existed
    policy = load_policy(payload, FlockingEnv(num_envs=1, scenario="static", seed=0))
    assert policy is not None
    with pytest.raises(CheckpointError, match="obstacle_order='index'.*obstacle_order='nearest'.*env.obstacle_order=index"):
        load_policy(payload, FlockingEnv(num_envs=1, scenario="static", seed=0, obstacle_order="nearest"))


def test_without_obstacles_the_order_does_not_matter():
    payload = load_checkpoint(resolve_checkpoint("pretrained:free_maddpg"))
    assert load_policy(payload, FlockingEnv(num_envs=1, scenario="free", seed=0, obstacle_order="nearest"))
