"""flock-report: convergence statistics by hand, and the figures/table of real (smoke) runs."""
import shutil

import numpy as np
import pytest
import yaml

from pathlib import Path

from matplotlib.collections import PolyCollection

from flock_torchrl.report import Run, episodes_to_level, episodes_to_threshold, scenario_figure, seed_band, smooth
from tests.helpers import run_cli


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


def test_seed_band_and_smoothing():
    grid = np.array([0.0, 1.0, 2.0])
    short = np.array([0.0, 1.0])  # a seed still running: it has not reached step 2
    curves = [(grid, np.array([1.0, 2.0, 3.0])), (grid, np.array([3.0, 4.0, 5.0])), (short, np.array([2.0, 6.0]))]
    mean, low, high = seed_band(curves, grid)
    np.testing.assert_allclose(mean, [2.0, 4.0, 4.0])
    np.testing.assert_allclose(low, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(high, [3.0, 6.0, 5.0])
    np.testing.assert_allclose(smooth(np.array([0.0, 2.0, 4.0]), 2), [0.0, 1.0, 3.0])


def _synthetic_runs(seeds: int = 4) -> list[Run]:
    """Seeds whose eval success sits near 1 (one dips) and whose CCBRR sits near 0 (one spikes)."""
    gen = np.random.default_rng(0)
    steps = np.arange(0, 2000, 100)
    runs = []
    for seed in range(seeds):
        success = np.clip(1.0 - gen.exponential(0.02, steps.size), 0.0, 1.0)
        ccbrr = gen.exponential(0.05, steps.size)
        if seed == 0:
            success[5:9], ccbrr[5:9] = 0.6, 3.0
        runs.append(Run(Path(f"run{seed}"), "static", "per_maddpg", seed,
                        scalars={"eval/success": (steps, success), "eval/ccbrr": (steps, ccbrr)}))
    return runs


def _band_y(ax) -> np.ndarray:
    (band,) = [c for c in ax.collections if isinstance(c, PolyCollection)]
    return np.concatenate([path.vertices[:, 1] for path in band.get_paths()])


def test_bands_of_bounded_metrics_stay_in_their_range():
    runs = _synthetic_runs()
    fig = scenario_figure("static", runs, window=1)
    panels = {ax.get_title(): ax for ax in fig.axes}
    success, ccbrr = _band_y(panels["success"]), _band_y(panels["CCBRR"])
    assert success.min() >= 0.0 and success.max() <= 1.0
    assert ccbrr.min() >= 0.0
    # the band spans the seeds: down to the dipping seed's 0.6, up to the spiking seed's 3.0
    assert success.min() == pytest.approx(0.6) and ccbrr.max() == pytest.approx(3.0)
    # a mean ± t-interval band of these four seeds would leave [0, 1] where seed 0 dips
    values = np.vstack([r.scalars["eval/success"][1] for r in runs])
    assert (values.mean(0) + 3.182 * values.std(0, ddof=1) / 2).max() > 1.0
    assert "lowest to highest seed" in fig.get_suptitle()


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
