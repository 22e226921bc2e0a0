"""flock-eval flies each shipped policy in the env it was trained in, applies env overrides on top of that env,
and refuses an env whose observations the policy cannot read, naming the difference."""
import json

import pytest
from omegaconf import OmegaConf

from flock_torchrl.evaluate import eval_env_config, run
from flock_torchrl.evaluation import evaluate_checkpoint, resolve_checkpoint
from flock_torchrl.build import flocking_config
from flock_torchrl.checkpoint import CheckpointError, load_checkpoint

from tests.helpers import run_cli

SCENARIO = {name: name.split("_", 1)[0] for name in
            ("free_maddpg", "free_per_maddpg", "static_maddpg", "static_per_maddpg", "dynamic_maddpg",
             "dynamic_per_maddpg", "free_per_maddpg_n6", "static_per_maddpg_n6")}
EPISODES, SEED = 6, 123
KEYS = ("success", "ccbrr", "ccbro", "connectivity", "mdbrt", "mdbrr", "episode_return")
# Computed with the code before checkpoints were migrated and flock-eval applied overrides on top of the checkpoint's
# env (commit b3f5920), where the shipped policies loaded as format version 1 with FlockingConfig's old default
# obstacle_order="index":  evaluate_checkpoint(f"pretrained:{name}", episodes=6, seed=123)  (torch 2.14.1, CPU).
# static_per_maddpg was re-shipped later (the default recipe's seed 2, format version 2): its reference is that
# policy's, computed the same way when it was shipped.
REFERENCE = {
    "free_maddpg": (1.0, 0.0, 0.0, 1.0, 0.3190891, 0.1449168, 33.810062),
    "free_per_maddpg": (1.0, 0.1666667, 0.0, 1.0, 0.3235132, 0.1504553, 33.361355),
    "static_maddpg": (1.0, 0.0, 1.1666666, 1.0, 0.3218022, 0.1516983, 36.960941),
    "static_per_maddpg": (1.0, 0.0, 1.0, 1.0, 0.3422672, 0.148612, 33.816357),  # re-shipped; see below
    "dynamic_maddpg": (1.0, 0.0, 5.6666665, 1.0, 0.3229823, 0.1441329, 31.610861),
    "dynamic_per_maddpg": (1.0, 0.3333333, 2.1666667, 0.9388888, 0.3532403, 0.1480877, 11.658643),
    "free_per_maddpg_n6": (1.0, 0.0, 0.0, 1.0, 0.3537336, 0.1790468, 40.156178),  # six robots; an AMD EPYC
    "static_per_maddpg_n6": (1.0, 0.3333333, 2.3333333, 1.0, 0.4235682, 0.1785865, 26.7637882),  # six robots; AMD EPYC
}
# The six-robot set policy flown zero-shot with ten robots, computed the same way with env_overrides={"n_robots": 10}
REFERENCE_N10 = (0.8333333, 16.5, 0.0, 1.0, 0.3762479, 0.2181994, -12.238675)


# The counts and fractions (success, CCBRR, CCBRO, connectivity) must match exactly. The means of distances and the
# return are sums of float32 terms that round differently on other CPUs (these references: an Intel Xeon; on an AMD
# EPYC, static_per_maddpg's return is 25.0335 with one torch thread and 25.0263 with two, 2.4e-4 relative off), so
# they get 1e-3. A changed observation layout or policy moves the counts and the return by far more.
EXACT, FLOAT_REL = 4, 1e-3


def as_reference(metrics: dict) -> tuple:
    return tuple(metrics[key] for key in KEYS)


def matches_reference(metrics: dict, reference: tuple) -> bool:
    values = as_reference(metrics)
    return (values[:EXACT] == pytest.approx(reference[:EXACT], rel=1e-6, abs=1e-6)
            and values[EXACT:] == pytest.approx(reference[EXACT:], rel=FLOAT_REL))


def eval_in_process(compose_config, tmp_path, name: str, *overrides: str) -> dict:
    """``flock-eval checkpoint=pretrained:<name> <overrides>`` on the reference episodes, without a subprocess."""
    task = [f"checkpoint=pretrained:{name}", *overrides, f"eval.episodes={EPISODES}", f"eval.num_envs={EPISODES}",
            f"eval.seed={SEED}", "eval.gif=false", f"eval.output_dir={tmp_path}"]
    return run(compose_config(*task), overrides=task)


@pytest.mark.parametrize("name", sorted(SCENARIO))
def test_shipped_policies_fly_exactly_as_before(name):
    metrics = evaluate_checkpoint(f"pretrained:{name}", episodes=EPISODES, seed=SEED)
    assert matches_reference(metrics, REFERENCE[name]), as_reference(metrics)


@pytest.mark.parametrize("with_scenario", [False, True], ids=["no override", "env=<its scenario>"])
@pytest.mark.parametrize("name", sorted(SCENARIO))
def test_flock_eval_flies_every_shipped_policy_in_its_env(compose_config, tmp_path, name, with_scenario):
    overrides = [f"env={SCENARIO[name]}"] if with_scenario else []
    metrics = eval_in_process(compose_config, tmp_path, name, *overrides)
    assert matches_reference(metrics, REFERENCE[name]), as_reference(metrics)
    assert json.loads((tmp_path / "metrics.json").read_text())["scenario"] == SCENARIO[name]


@pytest.mark.parametrize("name, override", [("static_maddpg", "env.max_steps=60"),
                                            ("static_maddpg", "env.obstacle_order=index"),
                                            ("static_per_maddpg", "env/reward=contact"),
                                            ("dynamic_per_maddpg", "env.reward.obstacle_lookahead=0.5")])
def test_a_no_op_override_gives_identical_metrics(compose_config, tmp_path, name, override):
    metrics = eval_in_process(compose_config, tmp_path, name, override)
    assert matches_reference(metrics, REFERENCE[name]), as_reference(metrics)


def test_flock_eval_flies_the_six_robot_policy_with_ten(compose_config, tmp_path):
    metrics = eval_in_process(compose_config, tmp_path, "free_per_maddpg_n6", "env.n_robots=10")
    assert matches_reference(metrics, REFERENCE_N10), as_reference(metrics)


def test_overrides_apply_on_top_of_the_checkpoint_env(compose_config):
    trained = load_checkpoint(resolve_checkpoint("pretrained:static_maddpg"))["config"]["env"]  # tuned, index

    def env_for(*overrides):
        return flocking_config(eval_env_config(trained, compose_config(*overrides), overrides))

    assert env_for() == flocking_config(OmegaConf.create(trained))
    assert env_for().obstacle_order == "index" and env_for().reward.obstacle_collision_cost == 0.05
    short = env_for("env.max_steps=30")
    assert (short.max_steps, short.obstacle_order, short.reward) == (30, "index", env_for().reward)
    moving = env_for("env=dynamic")  # the scenario changes, the checkpoint's reward stays (not env/reward=contact)
    assert (moving.scenario, moving.reward, moving.obstacle_order) == ("dynamic", env_for().reward, "index")
    paper = env_for("env=dynamic", "env/reward=paper", "env.reward.w_goal=2")
    assert (paper.reward.separation_margin, paper.reward.cohesion_cap, paper.reward.w_goal) == (0.0, None, 2.0)


@pytest.mark.parametrize("name, overrides, message", [
    ("free_per_maddpg", ["env=static"],
     "pretrained:free_per_maddpg was trained with 0 obstacles; env=static has 5: the observation sizes differ "
     "(override env.n_obstacles=0 to fly it in the static scenario without obstacles)"),
    ("static_per_maddpg", ["env=free"],
     "pretrained:static_per_maddpg was trained with 5 obstacles; env=free has 0: the observation sizes differ "
     "(override env.n_obstacles=5 to fly it in the free scenario with 5 obstacles)"),
    ("static_maddpg", ["env=static", "env.obstacle_order=nearest"],
     "pretrained:static_maddpg was trained with obstacle_order='index'; env=static env.obstacle_order=nearest has "
     "obstacle_order='nearest': the observation layouts differ (override env.obstacle_order=index)"),
    ("dynamic_per_maddpg", ["env.n_robots=4"],
     "pretrained:dynamic_per_maddpg was trained with 3 robots; env.n_robots=4 has 4: the observation sizes differ "
     "(override env.n_robots=3)"),
])
def test_a_layout_mismatch_is_refused_naming_the_difference(compose_config, tmp_path, name, overrides, message):
    with pytest.raises(CheckpointError) as info:
        eval_in_process(compose_config, tmp_path, name, *overrides)
    assert str(info.value) == message


def test_the_suggested_override_flies_it(compose_config, tmp_path):
    metrics = eval_in_process(compose_config, tmp_path, "free_per_maddpg", "env=static", "env.n_obstacles=0")
    assert metrics["scenario"] == "static" and metrics["ccbro"] == 0.0


@pytest.mark.integration
def test_flock_eval_cli_with_the_policys_scenario_and_a_refused_one(tmp_path):
    common = [f"eval.episodes={EPISODES}", f"eval.num_envs={EPISODES}", f"eval.seed={SEED}", "eval.gif=false"]
    proc = run_cli("flock_torchrl.evaluate", "checkpoint=pretrained:static_maddpg", "env=static", *common,
                   f"hydra.run.dir={tmp_path / 'ok'}")
    assert matches_reference(json.loads(proc.stdout.strip().splitlines()[-1]), REFERENCE["static_maddpg"])
    proc = run_cli("flock_torchrl.evaluate", "checkpoint=pretrained:free_per_maddpg", "env=static", *common,
                   f"hydra.run.dir={tmp_path / 'refused'}", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "trained with 0 obstacles; env=static has 5" in proc.stderr
