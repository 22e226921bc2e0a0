"""model=deepsets: composes, refuses typos and contradictions, and its checkpoints fly any number of robots."""
import json

import pytest
import torch
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from omegaconf.errors import ConfigKeyError

from flock_torchrl.config import validate_config
from flock_torchrl.envs import FlockingEnv
from flock_torchrl.evaluation import load_policy
from flock_torchrl.modules import DeepSetsActor, TanhBoundedActor
from flock_torchrl.build import make_env, make_loss
from flock_torchrl.checkpoint import CheckpointError
from tests.helpers import run_cli


@pytest.mark.parametrize("env", ["free", "static", "dynamic"])
def test_deepsets_composes_with_every_scenario_and_implies_sharing(compose_config, env):
    cfg = validate_config(compose_config("model=deepsets", f"env={env}"))
    assert cfg.model.name == "deepsets" and cfg.algorithm.parameter_sharing
    assert cfg.model.set_encoder.pooling == "mean_max"
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    default = validate_config(compose_config(f"env={env}"))
    assert default.model.name == "mlp" and default.model.set_encoder is None and not default.algorithm.parameter_sharing


def test_a_typo_in_the_set_encoder_fails_at_compose_time(compose_config):
    with pytest.raises((ConfigCompositionException, ConfigKeyError)) as info:
        compose_config("model=deepsets", "model.set_encoder.num_cell=8")
    assert "num_cell" in str(info.value) + str(info.value.__cause__)


@pytest.mark.parametrize("overrides, message", [
    (["model=deepsets", "algorithm.parameter_sharing=false"],
     "model=deepsets shares one actor and one critic over all robots, but algorithm.parameter_sharing=false"),
    (["model=deepsets", "model.set_encoder.pooling=sum"], "model.set_encoder.pooling='sum' is not one of"),
    (["model=deepsets", "algorithm.update_mode=batched"], "update_mode=batched does not support parameter_sharing"),
    (["model.name=transformer"], "model.name='transformer' is not one of"),
    (["model.name=deepsets"], "model=deepsets needs model.set_encoder"),
])
def test_contradictory_settings_fail_in_one_line(compose_config, overrides, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")) as info:
        validate_config(compose_config(*overrides))
    assert "\n" not in str(info.value)


def payload_of(cfg, n_robots: int) -> dict:
    """A checkpoint payload (config and loss) of freshly built networks for ``n_robots`` robots."""
    cfg.env.n_robots = n_robots
    torch.manual_seed(0)
    loss = make_loss(cfg, make_env(cfg.env, num_envs=1, seed=0, device="cpu"))
    return {"config": OmegaConf.to_container(cfg, resolve=True), "loss": loss.state_dict()}


def test_a_deepsets_checkpoint_of_6_robots_flies_10(compose_config):
    cfg = compose_config("model=deepsets", "env=static")
    payload = payload_of(cfg, 6)
    env = FlockingEnv(num_envs=2, scenario="dynamic", n_robots=10, n_obstacles=3, seed=0)
    policy = load_policy(payload, env)
    assert isinstance(policy.module, DeepSetsActor)
    for key, value in policy.state_dict().items():
        assert torch.equal(value, payload["loss"][f"actor_network_params.{key}"])
    td = policy(env.reset())
    assert td["agents", "action"].shape == (2, 10, 2)
    assert env.step(td)["next", "agents", "observation"].shape[-2] == 10


def test_an_mlp_checkpoint_still_refuses_another_flock_size(compose_config):
    payload = payload_of(compose_config("env=free"), 6)
    assert isinstance(load_policy(payload, FlockingEnv(num_envs=1, scenario="free", n_robots=6, seed=0)).module,
                      TanhBoundedActor)
    with pytest.raises(CheckpointError, match="was trained with 6 robots; this env has 10"):
        load_policy(payload, FlockingEnv(num_envs=1, scenario="free", n_robots=10, seed=0))


@pytest.mark.integration
@pytest.mark.parametrize("model, flown", [("deepsets", 10), ("local", 20)])
def test_train_a_set_model_with_6_robots_and_evaluate_with_more(tmp_path, model, flown):
    run_dir = tmp_path / "run"
    run_cli("flock_torchrl.train", "experiment=smoke", "train.progress=false", f"model={model}", "env.n_robots=6",
            "logger=csv", f"hydra.run.dir={run_dir}")
    checkpoint = run_dir / "checkpoints" / "last.pt"
    payload = torch.load(checkpoint, weights_only=True)
    assert payload["counters"]["update_rounds"] > 0 and payload["config"]["model"]["name"] == model
    out = tmp_path / "eval"
    run_cli("flock_torchrl.evaluate", f"checkpoint={checkpoint}", f"env.n_robots={flown}", "eval.episodes=2",
            "eval.num_envs=2", "eval.gif=false", f"eval.output_dir={out}", f"hydra.run.dir={tmp_path / 'hydra'}")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and metrics["checkpoint"] == str(checkpoint)
