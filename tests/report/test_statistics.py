"""flock-report's statistics: the table's IQM [lo, hi] and probability of improvement, the figures' bands (the
same intervals), the sample-efficiency figure; and the command on two smoke runs per algorithm."""
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from matplotlib.collections import PolyCollection
from torch.utils.tensorboard import SummaryWriter

from flock_torchrl.metrics.aggregate import iqm_interval, probability_of_improvement_interval
from flock_torchrl.report import (
    Run, iqm_band, plot_sample_efficiency, sample_efficiency_figure, scenario_figure, seed_band, summary_table,
)
from tests.helpers import run_cli, tensorboard_scalars

INTERVAL = r"-?\d+\.\d{3} \[-?\d+\.\d{3}, -?\d+\.\d{3}\]"  # "IQM [lo, hi]"
STEPS = np.arange(0, 1000, 100)


def _runs(scenario: str = "free") -> list[Run]:
    """Three seeds per algorithm; per_maddpg's eval success ends higher and its CCBRR lower than maddpg's."""
    gen = np.random.default_rng(1)
    runs = []
    for algorithm, level, contacts in (("maddpg", 0.6, 3.0), ("per_maddpg", 0.95, 0.5)):
        for seed in range(3):
            success = np.clip(np.linspace(0.0, level, STEPS.size) + gen.normal(0, 0.05, STEPS.size), 0.0, 1.0)
            ccbrr = np.maximum(0.0, np.linspace(10.0, contacts, STEPS.size) + gen.normal(0, 1.0, STEPS.size))
            ret = np.linspace(-200.0, -200.0 + 150 * level, STEPS.size) + gen.normal(0, 5, STEPS.size)
            runs.append(Run(Path(f"{algorithm}{seed}"), scenario, algorithm, seed, scalars={
                "eval/success": (STEPS, success), "eval/ccbrr": (STEPS, ccbrr), "eval/episode_return": (STEPS, ret),
                "train/episode_return": (STEPS, ret)}))
    return runs


def _band(ax, index: int = 0) -> np.ndarray:
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    return np.concatenate([path.vertices[:, 1] for path in bands[index].get_paths()])


def test_the_figure_band_is_the_table_interval_at_every_step():
    runs = [r for r in _runs() if r.algorithm == "maddpg"]
    curves = [r.scalars["eval/success"] for r in runs]
    value, low, high = iqm_band(curves, STEPS)
    for step in range(STEPS.size):
        interval = iqm_interval([c[1][step] for c in curves])
        assert (value[step], low[step], high[step]) == (interval.value, interval.low, interval.high)
    _, lowest, highest = seed_band(curves, STEPS)
    assert (lowest <= low).all() and (high <= highest).all()


def test_figures_draw_bands_inside_the_metric_range():
    runs = _runs()
    panels = {ax.get_title(): ax for ax in scenario_figure("free", runs, window=1).axes}
    for index in (0, 1):
        assert 0.0 <= _band(panels["success"], index).min() and _band(panels["success"], index).max() <= 1.0
        assert 0.0 <= _band(panels["CCBRR"], index).min()
    efficiency = {ax.get_title(): ax for ax in sample_efficiency_figure(runs).axes}
    assert sorted(efficiency) == ["free: eval return", "free: eval success"]
    success = efficiency["free: eval success"]
    assert [line.get_label() for line in success.lines] == ["maddpg (n=3)", "per_maddpg (n=3)"]
    assert 0.0 <= min(_band(success, i).min() for i in (0, 1)) and max(_band(success, i).max() for i in (0, 1)) <= 1.0
    np.testing.assert_array_equal(success.lines[1].get_ydata(),
                                  iqm_band([r.scalars["eval/success"] for r in runs[3:]], STEPS)[0])


def test_the_sample_efficiency_figure_pools_scenarios_stratified():
    runs = _runs("free") + _runs("static")
    titles = [ax.get_title() for ax in sample_efficiency_figure(runs).axes if ax.axison]
    assert titles == ["free: eval success", "static: eval success",
                      "all scenarios: eval success\n(bootstrap stratified by scenario)",
                      "free: eval return", "static: eval return"]


def test_the_sample_efficiency_figure_needs_two_runs_of_a_group(tmp_path):
    one_each = [r for r in _runs() if r.seed == 0]
    assert plot_sample_efficiency(one_each, tmp_path) is None and not list(tmp_path.iterdir())
    assert plot_sample_efficiency(_runs(), tmp_path) == tmp_path / "sample_efficiency.png"
    assert (tmp_path / "sample_efficiency.png").stat().st_size > 0


def test_the_table_gives_iqm_intervals_and_probabilities_of_improvement():
    runs = _runs()
    table = summary_table(runs)
    assert table.splitlines()[0].startswith("per scenario and algorithm: IQM over seeds")
    (row,) = [line for line in table.splitlines() if line.startswith("| free | per_maddpg | 3 |")]
    cells = row.strip("| ").split(" | ")
    success = iqm_interval([r.scalars["eval/success"][1][-1] for r in runs[3:]])
    assert cells[6] == f"{success.value:.3f} [{success.low:.3f}, {success.high:.3f}]"
    assert cells[11] == "n/a" and re.fullmatch(INTERVAL, cells[12])  # connectivity not logged; the return
    # the early-learning return: each run's logged training returns up to episode 10,000, averaged by hand
    early = []
    for r in runs[3:]:
        steps, values = r.scalars["train/episode_return"]
        kept = [v for step, v in zip(steps.tolist(), values.tolist()) if step <= 10_000]
        early.append(sum(kept) / len(kept))
    expected = iqm_interval(early)
    assert cells[5] == f"{expected.value:.2f} [{expected.low:.2f}, {expected.high:.2f}]"
    assert 0.0 <= success.low <= success.high <= 1.0

    better = probability_of_improvement_interval([r.scalars["eval/success"][1][-1] for r in runs[3:]],
                                                 [r.scalars["eval/success"][1][-1] for r in runs[:3]])
    assert (f"- free, success: probability of improvement P(per_maddpg > maddpg) = {better.value:.2f} "
            f"[{better.low:.2f}, {better.high:.2f}]") in table.splitlines()
    (contacts,) = [line for line in table.splitlines() if line.startswith("- free, ccbrr")]
    assert contacts.startswith("- free, ccbrr (lower is better): probability of improvement P(per_maddpg < maddpg) = ")
    assert not any(line.startswith("- free, connectivity") for line in table.splitlines())  # nobody has it


def test_the_table_counts_the_runs_that_meet_the_quality_bar_against_the_controller():
    controller = {"success": 0.9, "ccbrr": 1.0, "ccbro": 0.80, "mdbrt": 0.0, "mdbrr": 0.0, "connectivity": 0.9,
                  "episode_return": 0.0}
    finals = {  # static: success >= 0.90, CCBRR <= 0.5, CCBRO <= the controller's 0.80, connectivity >= 0.95
        0: {"success": 0.95, "ccbrr": 0.2, "ccbro": 0.70, "connectivity": 0.99},  # all four
        1: {"success": 0.95, "ccbrr": 0.2, "ccbro": 0.81, "connectivity": 0.99},  # CCBRO above the controller's
        2: {"success": 0.80, "ccbrr": 0.9, "ccbro": 0.70, "connectivity": 0.99},  # success and CCBRR missed
        3: {"success": 0.90, "ccbrr": 0.5, "ccbro": 0.80, "connectivity": 0.95},  # all four, each at its limit
    }
    runs = [Run(Path(f"r{seed}"), "static", "per_maddpg", seed, config={"env": {"scenario": "static"}},
                final={**metrics, "mdbrt": 0.0, "mdbrr": 0.0, "episode_return": 0.0})
            for seed, metrics in finals.items()]
    runs.append(Run(Path("r9"), "static", "per_maddpg", 9))  # not evaluated on the fresh episodes: not counted
    table = summary_table(runs, {"static": {"olfati_saber": controller}})
    assert ("- static, per_maddpg: whole bar 2/4, >= 3 of 4 criteria 3/4 (criteria met by seed: 0: 4, 1: 3, 2: 2, "
            "3: 4)") in table.splitlines()
    assert "quality bar" not in summary_table(runs)  # without the controller's evaluation, no verdict


def test_one_algorithm_has_no_probability_of_improvement():
    table = summary_table([r for r in _runs() if r.algorithm == "maddpg"])
    assert "probability of improvement" not in table and "| free | maddpg | 3 |" in table


def _as(source: Path, target: Path, algorithm: str, seed: int, success: float, step: int) -> None:
    """A copy of the smoke run ``source`` as another algorithm and seed, with one more evaluation at ``step``."""
    shutil.copytree(source, target)
    config = yaml.safe_load((target / ".hydra" / "config.yaml").read_text())
    config["seed"], config["algorithm"]["name"] = seed, algorithm
    (target / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    writer = SummaryWriter(str(target / "tensorboard"), filename_suffix=".later")
    writer.add_scalar("eval/success", success, step)
    writer.add_scalar("eval/episode_return", -100.0 * (1.0 - success), step)
    writer.add_scalar("eval/ccbrr", 4.0 * (1.0 - success), step)
    writer.close()


@pytest.mark.integration
def test_report_on_two_smoke_runs_per_algorithm(tmp_path):
    smoke = tmp_path / "smoke"
    run_cli("flock_torchrl.train", "experiment=smoke", "env=free", "train.progress=false", f"hydra.run.dir={smoke}")
    step = tensorboard_scalars(smoke)["eval/success"][-1][0] + 40
    sweep = tmp_path / "sweep"
    for algorithm, seed, success in (("per_maddpg", 0, 1.0), ("per_maddpg", 1, 0.875), ("maddpg", 0, 0.5),
                                     ("maddpg", 1, 0.625)):
        _as(smoke, sweep / f"{algorithm}_free_seed{seed}", algorithm, seed, success, step)
    out, table = tmp_path / "figures", tmp_path / "table.md"
    proc = run_cli("flock_torchrl.report", str(sweep), "--out", str(out), "--table", str(table), "--eval-episodes",
                   "0", "--window", "2")
    assert f"wrote {out / 'sample_efficiency.png'}" in proc.stdout and (out / "learning_curves_free.png").is_file()
    lines = proc.stdout.splitlines()
    assert "IQM" in lines[lines.index(f"wrote {out / 'sample_efficiency.png'}") + 1]
    (per,) = [line for line in lines if line.startswith("| free | per_maddpg | 2 |")]
    (base,) = [line for line in lines if line.startswith("| free | maddpg | 2 |")]
    assert per.split(" | ")[6] == "0.938 [0.875, 1.000]" and base.split(" | ")[6] == "0.562 [0.500, 0.625]"
    assert all(re.fullmatch(INTERVAL, cell) for cell in per.strip("| ").split(" | ")[6:])
    assert "- free, success: probability of improvement P(per_maddpg > maddpg) = 1.00 [1.00, 1.00]" in lines
    assert "- free, episode_return: probability of improvement P(per_maddpg > maddpg) = 1.00 [1.00, 1.00]" in lines
    assert "- free, ccbrr (lower is better): probability of improvement P(per_maddpg < maddpg) = 1.00 [1.00, 1.00]" \
        in lines
    assert table.read_text().strip() == proc.stdout[proc.stdout.index("per scenario and algorithm"):].strip()
