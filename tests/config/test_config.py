"""Every config composes and builds; typos and wrong types fail at compose time, naming the key."""
import itertools
from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from omegaconf.errors import ConfigKeyError, ValidationError

from flock_torchrl.config import validate_config
from flock_torchrl.envs import FlockingConfig
from flock_torchrl.hydra_app import CONFIG_PATH
from flock_torchrl.build import flocking_config


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (Path(CONFIG_PATH) / group).glob("*.yaml"))


def test_groups_have_the_documented_options():
    # every file of a group is a selectable choice: no base files that `env=_base` could pick
    assert options("env") == ["dynamic", "free", "static"]
    assert options("env/reward") == ["contact", "firm", "paper", "tuned"]
    assert options("algorithm") == ["maddpg", "per_maddpg"]
    assert options("replay") == ["proportional", "rank", "uniform"]
    assert options("logger") == ["csv", "none", "tensorboard"]
    assert options("experiment") == ["main", "paper", "quick", "smoke"]
    assert options("model") == ["deepsets", "local", "mlp"]


@pytest.mark.parametrize("env, reward", list(itertools.product(options("env"), options("env/reward"))))
def test_every_reward_preset_composes_with_every_scenario(compose_config, env, reward):
    cfg = validate_config(compose_config(f"env={env}", f"env/reward={reward}"))
    assert flocking_config(cfg.env).scenario == env


@pytest.mark.parametrize(
    "env, algorithm, replay, experiment",
    list(itertools.product(options("env"), options("algorithm"), options("replay"), options("experiment"))),
)
def test_every_config_composes_validates_and_builds(compose_config, env, algorithm, replay, experiment):
    cfg = compose_config(f"env={env}", f"algorithm={algorithm}", f"replay={replay}", f"experiment={experiment}")
    validate_config(cfg)
    assert cfg.env.scenario == env and cfg.algorithm.name == algorithm and cfg.replay.name == replay
    flocking_config(cfg.env)
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)


def test_experiment_paper_is_the_paper_run(compose_config):
    cfg = compose_config("experiment=paper")
    assert (cfg.algorithm.name, cfg.replay.name, cfg.env.scenario) == ("per_maddpg", "rank", "static")
    assert cfg.train.episodes == 60000 and cfg.algorithm.batch_size == 1024
    assert cfg.algorithm.learning_starts == 1024 * 60 and cfg.algorithm.update_every == 100
    assert (cfg.algorithm.gamma, cfg.algorithm.tau, cfg.algorithm.actor_lr) == (0.95, 0.01, 0.01)
    assert cfg.replay.capacity == 1_000_000 and cfg.replay.sampler.alpha == 0.7 and cfg.replay.sampler.beta == 0.5
    assert (cfg.algorithm.critic_lr, cfg.algorithm.lr_final_fraction) == (0.01, 1.0)  # constant, as in the paper


def test_the_default_is_the_paper_run_with_the_main_recipe(compose_config):
    default, paper = compose_config(), compose_config("experiment=paper")
    assert (default.algorithm.actor_lr, default.algorithm.critic_lr, default.algorithm.lr_final_fraction) == (
        0.01, 0.01, 0.1)  # the paper's rate, decaying to 10% of it
    for key in ("lr_final_fraction",):
        default.algorithm[key] = paper.algorithm[key]
    assert default == paper  # nothing else differs: the same budget, cadence, reward and replay


def test_algorithm_picks_its_replay_unless_overridden(compose_config):
    assert compose_config("algorithm=maddpg").replay.name == "uniform"
    assert compose_config("algorithm=maddpg", "replay=proportional").replay.name == "proportional"


def test_the_defaults_come_from_the_dataclasses(compose_config):
    # conf/ holds choices only: with the tuned preset, an env group is FlockingConfig's defaults, and the algorithm
    # group MADDPGConfig's (the paper's numbers are checked in test_defaults_are_the_paper_run)
    from flock_torchrl.config import MADDPGConfig

    for scenario in ("free", "static", "dynamic"):
        composed = flocking_config(compose_config(f"env={scenario}", "env/reward=tuned").env)
        assert composed == FlockingConfig(scenario=scenario)
    assert FlockingConfig().obstacle_order == "nearest"  # the training default, also without Hydra
    for algorithm in ("maddpg", "per_maddpg"):
        values = OmegaConf.to_container(compose_config(f"algorithm={algorithm}", "experiment=paper").algorithm)
        assert values.pop("name") == algorithm and MADDPGConfig.from_dict(values) == MADDPGConfig()


def test_scenarios_default_to_their_shipped_reward(compose_config):
    rewards = {s: compose_config(f"env={s}").env.reward for s in ("free", "static", "dynamic")}
    assert (rewards["free"].collision_cost, rewards["free"].obstacle_lookahead) == (0.05, 0.0)
    static = rewards["static"]
    assert (static.collision_cost, static.obstacle_collision_cost, static.obstacle_lookahead) == (0.4, 0.6, 0.5)
    assert (rewards["dynamic"].obstacle_collision_cost, rewards["dynamic"].obstacle_lookahead) == (0.3, 0.5)
    paper = compose_config("env/reward=paper").env.reward
    paper_values = (paper.w_separation, paper.separation_margin, paper.cohesion_cap, paper.obstacle_lookahead)
    assert paper_values == (10, 0, None, 0)


def test_spec_keys_exist(compose_config):
    cfg = compose_config("seed=3", "device=cpu", "train.episodes=10", "env.num_envs=4", "env.n_robots=5",
                         "eval.episodes=7", "eval.seed=9", "logger=csv", "experiment=quick")
    assert (cfg.seed, cfg.train.episodes, cfg.env.num_envs, cfg.env.n_robots, cfg.eval.episodes) == (3, 10, 4, 5, 7)


@pytest.mark.parametrize("override, key", [("env.n_robot=4", "n_robot"), ("train.episode=3", "episode"),
                                           ("algorithm.noise.sigma=0.1", "sigma"), ("env.reward.w_gaol=1", "w_gaol")])
def test_misspelled_key_fails_at_compose_time(compose_config, override, key):
    with pytest.raises((ConfigCompositionException, ConfigKeyError)) as info:
        compose_config(override)
    assert key in str(info.value) + str(info.value.__cause__)


@pytest.mark.parametrize("override, key", [("env.n_robots=three", "n_robots"), ("algorithm.batch_size=1.5", "batch_size"),
                                           ("train.progress=maybe", "progress"),
                                           ("env.reward.cohesion_cap=big", "cohesion_cap"),
                                           ("algorithm.noise.anneal_fraction=most", "anneal_fraction")])
def test_wrong_type_fails_at_compose_time(compose_config, override, key):
    with pytest.raises((ConfigCompositionException, ValidationError)) as info:
        compose_config(override)
    assert key in str(info.value) + str(info.value.__cause__)


@pytest.mark.parametrize("override, message", [
    ("policy=greedy", "policy='greedy'"),
    ("algorithm.tau=2.0", "algorithm.tau must be in (0, 1], got 2.0"),
    ("env.num_envs=0", "env.num_envs=0"),
    ("env.scenario=maze", "unknown env.scenario 'maze'"),
    ("env.obstacle_order=closest", "unknown env.obstacle_order 'closest'"),
    ("env.rho_p=0.05", "env.rho_p (0.05) must be > rho_o"),
    ("env.reward.w_goal=-1", "env.reward.w_goal must be >= 0"),
    ("algorithm.lr_final_fraction=0", "algorithm.lr_final_fraction must be in (0, 1], got 0.0"),
])
def test_bad_values_are_rejected_naming_the_key(compose_config, override, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        validate_config(compose_config(override))


def test_bad_group_option_fails(compose_config):
    with pytest.raises(ConfigCompositionException, match="replay"):
        compose_config("replay=lifo")


@pytest.mark.parametrize("path, line, key", [("model/mlp.yaml", "actor:\n  num_cell: 32\n", "num_cell"),
                                             ("env/reward/firm.yaml", "obstacle_lookahed: 0.3\n", "obstacle_lookahed"),
                                             ("env/static.yaml", "n_robot: 4\n", "n_robot")])
def test_a_typo_inside_a_config_file_fails_at_compose_time(tmp_path, path, line, key):
    import shutil

    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from flock_torchrl.hydra_app import setup

    setup()
    conf = tmp_path / "conf"
    shutil.copytree(CONFIG_PATH, conf)
    with open(conf / path, "a") as handle:
        handle.write(line)
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        with pytest.raises(ConfigCompositionException) as info:
            compose(config_name="config")
    GlobalHydra.instance().clear()
    assert key in str(info.value) + str(info.value.__cause__)


def test_lr_schedule_decays_linearly_to_the_final_fraction(compose_config):
    from flock_torchrl.build import lr_scale, total_update_rounds

    cfg = compose_config("algorithm.lr_final_fraction=0.1")
    total = total_update_rounds(cfg)
    assert lr_scale(cfg, 0) == 1.0
    assert lr_scale(cfg, total // 2) == pytest.approx(0.55, abs=1e-3)
    assert lr_scale(cfg, total) == pytest.approx(0.1) and lr_scale(cfg, 2 * total) == pytest.approx(0.1)
    assert lr_scale(compose_config("experiment=paper"), total) == 1.0  # the paper's constant rates
    assert lr_scale(compose_config(), total) == pytest.approx(0.1)  # the main job's decay
