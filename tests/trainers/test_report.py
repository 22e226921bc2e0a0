"""flock-report: convergence statistics by hand, and the figures/table of real (smoke) runs."""
import shutil

import numpy as np
import pytest
import yaml

from flock_torchrl.report import episodes_to_level, episodes_to_threshold, mean_ci, smooth
from tests.trainers.conftest import run_cli


def test_episodes_to_threshold_reads_90_percent_of_the_improvement():
    steps = np.arange(0, 1000, 100)
    values = np.array([-100, -100, -80, -40, -12, -5, 0, 0, 0, 0], dtype=float)
    # start -100, final 0 -> threshold -10: first reached at step 500 (-5)
    assert episodes_to_threshold(steps, values, window=1) == 500
    assert np.isnan(episodes_to_threshold(steps[:1], values[:1]))


def test_episodes_to_level_reads_the_first_smoothed_crossing():
    steps = np.arange(1000, 7000, 1000)
    success = np.array([0.0, 0.5, 0.95, 0.7, 0.92, 1.0])
    assert episodes_to_level(steps, success, 0.9, window=1) == 3000
    assert episodes_to_level(steps, success, 0.9, window=2) == 6000  # trailing means .725 .825 .81, then .96
    assert np.isnan(episodes_to_level(steps, success, 1.1, window=1))


def test_mean_ci_and_smoothing():
    grid = np.array([0.0, 1.0, 2.0])
    curves = [(grid, np.array([1.0, 2.0, 3.0])), (grid, np.array([3.0, 4.0, 5.0]))]
    mean, half = mean_ci(curves, grid)
    np.testing.assert_allclose(mean, [2.0, 3.0, 4.0])
    np.testing.assert_allclose(half, 12.706 * np.sqrt(2.0) / np.sqrt(2))  # t(1 dof) * std / sqrt(n)
    np.testing.assert_allclose(smooth(np.array([0.0, 2.0, 4.0]), 2), [0.0, 1.0, 3.0])


@pytest.mark.integration
def test_report_on_runs_including_one_still_running(tmp_path):
    first = tmp_path / "sweep" / "per_maddpg_free_seed0"
    run_cli("flock_torchrl.train", "experiment=smoke", "env=free", "train.progress=false", f"hydra.run.dir={first}")
    second = tmp_path / "sweep" / "per_maddpg_free_seed1"
    shutil.copytree(first, second)
    config = yaml.safe_load((second / ".hydra" / "config.yaml").read_text())
    config["seed"] = 1
    (second / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    (second / "checkpoints" / "last.pt").unlink()  # as if still running: no final checkpoint yet
    out = tmp_path / "figures"
    proc = run_cli("flock_torchrl.report", str(tmp_path / "sweep"), "--out", str(out), "--table",
                   str(tmp_path / "table.md"), "--eval-episodes", "8", "--window", "2")
    assert (out / "learning_curves_free.png").is_file() and (out / "learning_curves_free.svg").is_file()
    table = (tmp_path / "table.md").read_text()
    assert "| free | per_maddpg | 2 |" in table and "episodes to success 0.9" in table
    assert "| free | olfati_saber |" in table and "| free | random |" in table
    assert "wrote" in proc.stdout


def test_report_evaluates_best_checkpoints_when_asked(tmp_path):
    run = tmp_path / "sweep" / "per_maddpg_free_seed0"
    run_cli("flock_torchrl.train", "experiment=smoke", "env=free", "train.progress=false", f"hydra.run.dir={run}")
    (run / "checkpoints" / "last.pt").unlink()  # only best.pt is left to evaluate
    common = [str(tmp_path / "sweep"), "--out", str(tmp_path / "figures"), "--eval-episodes", "8", "--window", "2"]
    best = run_cli("flock_torchrl.report", *common, "--checkpoint", "best")
    last = run_cli("flock_torchrl.report", *common, "--checkpoint", "last")
    assert "using its last in-training evaluation" not in best.stderr
    assert "using its last in-training evaluation" in last.stderr
