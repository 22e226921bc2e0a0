"""Checkpoints of format version 1 are migrated on load; load_policy refuses an env whose observation layout
differs from the checkpoint's."""
import pytest
import torch

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.evaluation import load_policy, resolve_checkpoint
from flock_torchrl.checkpoint import VERSION, CheckpointError, load_checkpoint, migrate, save_checkpoint


def v1_payload(name: str) -> dict:
    """A shipped policy as stored: format version 1."""
    payload = torch.load(resolve_checkpoint(f"pretrained:{name}"), weights_only=True)
    assert payload["version"] == 1
    return payload


def test_a_v1_config_without_obstacle_order_is_migrated_to_the_index_layout(tmp_path):
    payload = v1_payload("static_maddpg")
    assert "obstacle_order" not in payload["config"]["env"]  # written before the key existed
    loaded = load_checkpoint(resolve_checkpoint("pretrained:static_maddpg"))
    assert loaded["version"] == VERSION == 2 and loaded["config"]["env"]["obstacle_order"] == "index"
    assert "obstacle_order" not in payload["config"]["env"]  # migrate leaves its argument alone
    # a version-1 file saved again is written as the current version, with the migrated config
    path = save_checkpoint({k: v for k, v in loaded.items() if k not in ("format", "version")}, tmp_path / "v2.pt")
    assert torch.load(path, weights_only=True)["version"] == 2


def test_migration_keeps_an_explicit_order():
    payload = v1_payload("dynamic_per_maddpg")
    assert payload["config"]["env"]["obstacle_order"] == "nearest"
    assert migrate(payload)["config"]["env"]["obstacle_order"] == "nearest"
    current = {"version": 2, "config": {"env": {}}}
    assert migrate(current) is current


def test_an_unknown_version_is_refused(tmp_path):
    payload = v1_payload("free_maddpg")
    torch.save({**payload, "version": 7}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="has version 7; expected 2"):
        load_checkpoint(tmp_path / "future.pt")


def test_a_v1_policy_loads_into_an_index_env_only():
    assert v1_payload("static_maddpg")  # stored as version 1; load_checkpoint migrates it (load_policy does not again)
    payload = load_checkpoint(resolve_checkpoint("pretrained:static_maddpg"))
    assert load_policy(payload, FlockingEnv(num_envs=1, scenario="static", seed=0, obstacle_order="index"))
    with pytest.raises(CheckpointError, match=r"^checkpoint was trained with obstacle_order='index'; this env has "
                                              r"obstacle_order='nearest'.*\(override env.obstacle_order=index\)$"):
        load_policy(payload, FlockingEnv(num_envs=1, scenario="static", seed=0))


def test_without_obstacles_the_order_does_not_matter():
    payload = load_checkpoint(resolve_checkpoint("pretrained:free_maddpg"))
    assert load_policy(payload, FlockingEnv(num_envs=1, scenario="free", seed=0, obstacle_order="nearest"))


def test_a_baseline_outside_the_known_ones_is_refused_naming_it():
    from flock_torchrl.evaluation import baseline_policy

    env = FlockingEnv(num_envs=1, scenario="free", seed=0)
    with pytest.raises(ValueError, match=r"baseline policy must be one of \('olfati_saber', 'random'\), got 'greedy'"):
        baseline_policy("greedy", env, seed=0)
