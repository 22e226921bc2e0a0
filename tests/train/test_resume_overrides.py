"""resume=D honours only more episodes, logging, evaluation and checkpoint cadence; anything else is refused."""
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf, open_dict

from flock_torchrl.hydra_app import CONFIG_PATH, setup
from flock_torchrl.train import resumed_config
from flock_torchrl.checkpoint import save_checkpoint

ORIGINAL = ["experiment=smoke", "env=free", "logger=csv"]  # the run being resumed
DONE = 40  # episodes that run has done


def _compose(*overrides):
    """The composed config without its ``hydra`` node, and the group choices Hydra recorded."""
    setup()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
            cfg = compose(config_name="config", overrides=list(overrides), return_hydra_config=True)
    finally:
        GlobalHydra.instance().clear()
    choices = OmegaConf.to_container(cfg.hydra.runtime.choices)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices


@pytest.fixture
def run_dir(tmp_path):
    """A run dir as a smoke run leaves it: last.pt with its config, .hydra/hydra.yaml with its choices."""
    cfg, choices = _compose(*ORIGINAL)
    save_checkpoint({"config": OmegaConf.to_container(cfg, resolve=True), "counters": {"episodes": DONE},
                     "replay": {"size": 0}}, tmp_path / "checkpoints" / "last.pt")
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save({"hydra": {"runtime": {"choices": choices}}}, tmp_path / ".hydra" / "hydra.yaml")
    return tmp_path


def resume(run_dir, *overrides):
    command = [f"resume={run_dir}", *overrides]
    cfg, choices = _compose(*command)
    return resumed_config(cfg, command, choices)[0]


def test_plain_resume_restores_the_run_config_not_the_defaults(run_dir):
    cfg = resume(run_dir)
    assert cfg.train.episodes == 80 and cfg.env.scenario == "free" and cfg.replay.capacity == 10000
    assert cfg.logger.backend == "csv" and cfg.resume == str(run_dir)


def test_more_episodes_logging_and_cadences_are_honoured(run_dir):
    cfg = resume(run_dir, "train.episodes=200", "logger=tensorboard", "train.progress=false",
                 "train.eval_every=20", "train.figure_every=60", "train.checkpoint_every=60",
                 "train.keep_checkpoints=5", "train.save_buffer=false")
    assert cfg.train.episodes == 200 and cfg.logger.backend == "tensorboard" and cfg.train.progress is False
    assert (cfg.train.eval_every, cfg.train.figure_every, cfg.train.checkpoint_every) == (20, 60, 60)
    assert cfg.train.keep_checkpoints == 5 and cfg.train.save_buffer is False
    assert cfg.env.scenario == "free" and cfg.train.eval_episodes == 8  # the rest stays the run's


def test_a_logger_key_is_honoured(run_dir):
    assert resume(run_dir, "logger.backend=none").logger.backend == "none"


@pytest.mark.parametrize("override, named", [
    ("experiment=quick", "experiment (smoke -> quick)"),
    ("algorithm=maddpg", "algorithm (per_maddpg -> maddpg)"),
    ("replay=uniform", "replay (rank -> uniform)"),
    ("env=static", "env (free -> static)"),
    ("env/reward=contact", "env/reward (tuned -> contact)"),
])
def test_a_group_change_is_refused_naming_the_group(run_dir, override, named):
    with pytest.raises(ValueError) as error:
        resume(run_dir, override)
    message = str(error.value)
    assert message == f"resume cannot change {named}: it is fixed by the run's checkpoint; start a new run instead"


@pytest.mark.parametrize("override, named", [
    ("replay.capacity=5000", "replay.capacity (10000 -> 5000)"),
    ("model.actor.num_cells=32", "model.actor.num_cells (64 -> 32)"),
    ("model.critic.depth=3", "model.critic.depth (2 -> 3)"),
    ("seed=1", "seed (0 -> 1)"),
    ("env.max_steps=30", "env.max_steps (60 -> 30)"),
    ("algorithm.batch_size=32", "algorithm.batch_size (64 -> 32)"),
    ("train.eval_episodes=4", "train.eval_episodes (8 -> 4)"),
    ("num_threads=2", "num_threads (1 -> 2)"),
])
def test_a_key_change_is_refused_naming_the_key_and_both_values(run_dir, override, named):
    with pytest.raises(ValueError, match=rf"^resume cannot change {named.replace('(', '[(]').replace(')', '[)]')}: "
                                         r"it is fixed by the run's checkpoint; start a new run instead$"):
        resume(run_dir, override)


def test_several_refusals_are_named_in_one_line(run_dir):
    with pytest.raises(ValueError) as error:
        resume(run_dir, "seed=1", "replay=uniform", "train.episodes=200")
    message = str(error.value)
    assert "\n" not in message and "seed (0 -> 1)" in message and "replay (rank -> uniform)" in message
    assert "they are fixed" in message and "train.episodes" not in message


def test_repeating_the_run_own_values_is_no_change(run_dir):
    cfg = resume(run_dir, "experiment=smoke", "env=free", "seed=0", "replay.capacity=10000")
    assert cfg.train.episodes == 80 and cfg.replay.capacity == 10000


def test_fewer_episodes_than_done_are_refused(run_dir):
    with pytest.raises(ValueError, match=rf"cannot lower train.episodes to 30: the run has already done {DONE}"):
        resume(run_dir, "train.episodes=30")
    assert resume(run_dir, f"train.episodes={DONE}").train.episodes == DONE  # as many: nothing left to do
