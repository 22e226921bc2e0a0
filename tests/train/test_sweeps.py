"""Multirun sweeps on real launchers: each run gets its own self-contained directory."""
import pytest
import torch

from tests.helpers import run_cli

pytestmark = pytest.mark.integration

TINY = ["experiment=smoke", "env.num_envs=10", "train.episodes=40", "train.eval_every=40",
        "train.checkpoint_every=40", "logger=none", "train.progress=false"]


# joblib sweeps the algorithms, submitit (a process per job, polled) the seeds: between them every part of a run's
# directory name varies, and each launcher names, runs and skips its jobs through the same code path
LAUNCHERS = {"joblib": ["algorithm=maddpg,per_maddpg", "seed=0", "hydra.launcher.n_jobs=2"],
             "submitit_local": ["algorithm=per_maddpg", "seed=0,1", "hydra.launcher.timeout_min=10"]}


@pytest.mark.parametrize("launcher", sorted(LAUNCHERS))
def test_sweep_runs_every_combination_and_launched_again_leaves_them_as_they_are(tmp_path, launcher):
    command = ["-m", *TINY, *LAUNCHERS[launcher], f"hydra/launcher={launcher}", f"hydra.sweep.dir={tmp_path}"]
    run_cli("flock_torchrl.train", *command)
    checkpoints = sorted(tmp_path.glob("*/checkpoints/*.pt"))
    before = {path: path.read_bytes() for path in checkpoints}
    run_cli("flock_torchrl.train", *command)  # the same sweep again: every run is finished, none is trained again
    assert sorted(tmp_path.glob("*/checkpoints/*.pt")) == checkpoints
    assert all(path.read_bytes() == data for path, data in before.items())
    runs = sorted(p.name for p in tmp_path.iterdir() if p.is_dir() and not p.name.startswith("."))
    # <algorithm>_<scenario>_seed<seed>_<hash of the other overrides>, the same hash for every job of the sweep
    prefixes = {"joblib": ["maddpg_static_seed0", "per_maddpg_static_seed0"],
                "submitit_local": ["per_maddpg_static_seed0", "per_maddpg_static_seed1"]}[launcher]
    assert [name.rsplit("_", 1)[0] for name in runs] == prefixes
    assert len({name.rsplit("_", 1)[1] for name in runs}) == 1
    for name in runs:
        payload = torch.load(tmp_path / name / "checkpoints" / "last.pt", weights_only=True)
        assert payload["counters"]["episodes"] == 40
        assert payload["config"]["seed"] == int(name.rsplit("_", 1)[0][-1])
        assert (tmp_path / name / ".hydra" / "config.yaml").is_file()


def test_slurm_preset_composes(compose_config):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from flock_torchrl.hydra_app import CONFIG_PATH

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
    GlobalHydra.instance().clear()
    assert cfg.hydra.launcher.cpus_per_task == 2 and "SlurmLauncher" in cfg.hydra.launcher._target_


def test_a_sweep_launched_again_skips_runs_that_finished_without_their_buffer(tmp_path):
    command = ["-m", *TINY, "seed=0,1", f"hydra.sweep.dir={tmp_path}"]
    run_cli("flock_torchrl.train", *command, "train.final_buffer=false")
    lasts = sorted(tmp_path.glob("*/checkpoints/last.pt"))
    assert len(lasts) == 2 and all(torch.load(p, weights_only=True)["replay"] is None for p in lasts)
    before = {path: path.read_bytes() for path in tmp_path.glob("*/checkpoints/*.pt")}
    run_cli("flock_torchrl.train", *command)  # final_buffer is logistics: the same run directories, left as they are
    assert {path: path.read_bytes() for path in tmp_path.glob("*/checkpoints/*.pt")} == before
