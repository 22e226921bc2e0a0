"""The config dataclasses are the one source of every env and algorithm default: each field has its reason, the
Hydra schema is derived from them, and their validation names the bad key."""
import ast
import inspect
from dataclasses import dataclass, fields

import pytest
from omegaconf import OmegaConf
from omegaconf.errors import ValidationError

from flock_torchrl.config import MADDPGConfig, NoiseConfig
from flock_torchrl.config.schema import AlgorithmSchema, EnvSchema, derive_schema
from flock_torchrl.envs import FlockingConfig, RewardConfig

CLASSES = (FlockingConfig, RewardConfig, MADDPGConfig, NoiseConfig)


@pytest.mark.parametrize("config_class", CLASSES, ids=lambda c: c.__name__)
def test_every_field_has_a_reason_next_to_it(config_class):
    lines, _ = inspect.getsourcelines(config_class)
    tree = ast.parse(inspect.getsource(config_class))
    missing = []
    for node in tree.body[0].body:
        if isinstance(node, ast.AnnAssign):
            line, above = lines[node.lineno - 1], lines[node.lineno - 2].strip()
            if "#" not in line and not above.startswith("#"):
                missing.append(node.target.id)
    assert missing == []


def test_the_default_obstacle_order_is_the_training_default():
    assert FlockingConfig().obstacle_order == "nearest"
    assert OmegaConf.structured(EnvSchema).obstacle_order == "nearest"


def test_the_schema_holds_every_field_with_its_default():
    env = OmegaConf.to_container(OmegaConf.structured(EnvSchema))
    assert env.pop("num_envs") == 100  # the batch size, not a simulator field
    reward = env.pop("reward")
    assert reward == {f.name: getattr(RewardConfig(), f.name) for f in fields(RewardConfig)}
    expected = {f.name: getattr(FlockingConfig(), f.name) for f in fields(FlockingConfig) if f.name != "reward"}
    assert env == {**expected, "start_center": [-0.8, 0.8]}  # tuples become lists in the schema
    algorithm = OmegaConf.to_container(OmegaConf.structured(AlgorithmSchema))
    assert algorithm.pop("name") == "???"  # a choice of conf/algorithm/*.yaml
    assert MADDPGConfig.from_dict(algorithm) == MADDPGConfig()


def test_a_new_field_reaches_the_schema_with_its_type():
    @dataclass(frozen=True)
    class Toy:
        k: int = 3  # a new setting: nothing else to write
        limit: float | None = None
        pair: tuple[float, float] = (1.0, 2.0)

    node = OmegaConf.structured(derive_schema(Toy, "ToySchema"))
    assert (node.k, node.limit, list(node.pair)) == (3, None, [1.0, 2.0])
    node.limit = 0.5
    with pytest.raises(ValidationError, match="k"):
        node.k = "three"
    with pytest.raises(ValidationError):
        node.pair = ["a", 1]


@pytest.mark.parametrize("config, message", [
    (FlockingConfig(n_robots=0), "env.n_robots must be an int >= 1, got 0"),
    (FlockingConfig(n_obstacles=-1), "env.n_obstacles must be an int >= 0 or None, got -1"),
    (FlockingConfig(dt=0.0), "env.dt must be a finite number > 0, got 0.0"),
    (FlockingConfig(scenario="moon"), "unknown env.scenario 'moon'; expected one of ['dynamic', 'free', 'static']"),
    (FlockingConfig(reward=RewardConfig(w_wall=-2.0)),
     "env.reward.w_wall must be >= 0 (the paper's weights are positive), got -2.0"),
])
def test_env_validation_names_the_key(config, message):
    with pytest.raises(ValueError) as info:
        config.validate("env.")
    assert str(info.value) == message


@pytest.mark.parametrize("values, message", [
    ({"gamma": 1.5}, "algorithm.gamma must be in [0, 1], got 1.5"),
    ({"batch_size": 0, "learning_starts": 0}, "algorithm.batch_size must be an int >= 1, got 0"),
    ({"max_grad_norm": -1.0}, "algorithm.max_grad_norm must be null or a finite number > 0, got -1.0"),
    ({"noise": {"sigma_end": -0.1}},
     "algorithm.noise.sigma_end must be a finite number >= 0 (a standard deviation), got -0.1"),
    ({"noise": {"anneal_fraction": 1.5}},
     "algorithm.noise.anneal_fraction must be in [0, 1] (a fraction of train.episodes), got 1.5"),
    ({"batchsize": 3}, "unknown algorithm config key(s) ['algorithm.batchsize']"),
])
def test_algorithm_validation_names_the_key(values, message):
    with pytest.raises(ValueError) as info:
        MADDPGConfig.from_dict(values, prefix="algorithm.")
    assert str(info.value) == message
