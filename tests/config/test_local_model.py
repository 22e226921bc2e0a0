"""model=local: composes with the local observation, refuses contradictions, and its checkpoints fly any N."""
import pytest
import torch
from omegaconf import OmegaConf

from flock_torchrl.build import make_env, make_loss
from flock_torchrl.checkpoint import CheckpointError
from flock_torchrl.config import validate_config
from flock_torchrl.envs import FlockingEnv
from flock_torchrl.evaluation import load_policy
from flock_torchrl.modules import DeepSetsActor, LocalCritic


@pytest.mark.parametrize("env", ["free", "static", "dynamic"])
def test_local_composes_with_every_scenario_and_sets_the_local_observation(compose_config, env):
    cfg = validate_config(compose_config("model=local", f"env={env}"))
    assert cfg.model.name == "local" and cfg.algorithm.parameter_sharing
    assert cfg.env.observed_neighbours == cfg.model.critic_neighbours == 6
    loss = make_loss(cfg, make_env(cfg.env, num_envs=1, seed=0, device="cpu"))
    assert isinstance(loss.value_network.module, LocalCritic) and isinstance(loss.actor_network.module, DeepSetsActor)
    default = validate_config(compose_config(f"env={env}"))
    assert default.env.observed_neighbours is None and default.model.critic_neighbours is None


@pytest.mark.parametrize("overrides, message", [
    (["model=local", "env.observed_neighbours=null"], "model=local reads the local observation: set env.observed"),
    (["model=local", "model.critic_neighbours=0"], "model.critic_neighbours=0 must be an int >= 1"),
    (["model=deepsets", "env.observed_neighbours=6"], "model=deepsets's pooled critic reads every robot"),
    (["+model.critic_neighbours=4"], "model.critic_neighbours is read by model=local only"),
    (["model=local", "env.observed_neighbours=0"], "env.observed_neighbours must be an int >= 1"),
])
def test_contradictory_settings_fail_in_one_line(compose_config, overrides, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")) as info:
        validate_config(compose_config(*overrides))
    assert "\n" not in str(info.value)


def test_a_local_checkpoint_of_6_robots_flies_20_and_refuses_another_layout(compose_config):
    cfg = compose_config("model=local", "env=static")
    cfg.env.n_robots = 6
    torch.manual_seed(0)
    loss = make_loss(cfg, make_env(cfg.env, num_envs=1, seed=0, device="cpu"))
    payload = {"config": OmegaConf.to_container(cfg, resolve=True), "loss": loss.state_dict()}
    env = FlockingEnv(num_envs=2, scenario="static", n_robots=20, seed=0, observed_neighbours=6)
    td = load_policy(payload, env)(env.reset())
    assert td["agents", "action"].shape == (2, 20, 2)
    with pytest.raises(CheckpointError, match="observed_neighbours=6; this env has observed_neighbours=None"):
        load_policy(payload, FlockingEnv(num_envs=1, scenario="static", n_robots=6, seed=0))

