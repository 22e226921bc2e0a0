"""``flock-report``: figures and tables of a sweep, from the runs' TensorBoard event files.

Usage::

    flock-report multirun/2026-12-13_16-00-00 --out docs/figures --table docs/results.md

A run is any directory below the given paths that holds ``.hydra/config.yaml`` and ``tensorboard/``;
runs are grouped by (scenario, algorithm) and aggregated over seeds as rliable does (Agarwal et al., 2021; see
:mod:`flock_torchrl.metrics.aggregate`): the table gives, per scenario and algorithm, the number of runs and the
interquartile mean ("IQM") of each final metric with its 95% stratified-bootstrap interval ``[lo, hi]``, and, where a
scenario has two algorithms, the "probability of improvement" ``P(per_maddpg > maddpg)`` with its interval; with
``--eval-episodes`` (fresh episodes, the controller on the same ones), how many runs of each meet the whole quality
bar (:class:`~flock_torchrl.metrics.quality_bar.QualityBar`) and how many at least three of its four criteria, with
each seed's count; the learning-curve figures draw the same IQM over seeds and the same interval as their band, and
``sample_efficiency.png`` the IQM eval success and eval return against episodes (when some algorithm has two or
more runs of a scenario: with one there is no interval). No interval leaves a metric's range (success in [0, 1],
counts >= 0): a percentile interval of an IQM lies between the lowest and the highest seed.
Runs that are missing tags or still running are used for what they have; one without any scalars (no or
unreadable event files) is named in a warning.

What it refuses (one line on stderr, non-zero exit, nothing written): a path that does not exist or is not a
directory, ``--window`` below 1, a negative ``--eval-episodes`` or ``--eval-seed``, an ``--out`` that is a file or
lies below one, a ``--table`` that is a directory or lies below a file, a failed write (full disk, read-only
directory: the path and the space needed are named, no partial file is left). A run whose ``.hydra/config.yaml``
cannot be read or lacks its scenario, algorithm or seed is skipped with a warning naming the file; a run found
under two of the given paths counts once.
"""
from __future__ import annotations

import argparse
import functools
import itertools
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from flock_torchrl.files import WriteFailedError, write_figure_atomically, write_text_atomically
from flock_torchrl.cli import fail, non_negative_int, one_line, positive_int, show_warnings

if TYPE_CHECKING:
    from matplotlib.figure import Figure

logger = logging.getLogger("flock_torchrl.report")

CURVES = {
    "train/episode_return": "episode return",
    "eval/ccbrr": "CCBRR",
    "eval/ccbro": "CCBRO",
    "eval/mdbrt": "MDBRT",
    "eval/mdbrr": "MDBRR",
    "eval/success": "success",
}
SUCCESS_LEVEL = 0.9  # the "solved" level of the eval success curve in the convergence table
EARLY_EPISODES = 10_000  # the paper's Fig. 7 shows the first 10,000 episodes: the early-learning return is over them
FINAL_KEYS = ("success", "ccbrr", "ccbro", "mdbrt", "mdbrr", "connectivity", "episode_return")


@dataclass
class Run:
    path: Path
    scenario: str
    algorithm: str
    seed: int
    config: dict = field(default_factory=dict)
    scalars: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    final: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------- runs
def _run_of(run_dir: Path, config_path: Path) -> Run | None:
    """The :class:`Run` that ``config_path`` describes; ``None`` for a run that is no training run (no
    ``algorithm``: e.g. a ``flock-eval`` output) or has no ``tensorboard/``.

    Raises:
        ValueError: the config cannot be read or parsed, or lacks ``env.scenario``, ``algorithm.name`` or ``seed``.
    """
    try:
        config = yaml.safe_load(config_path.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = "" if mark is None else f" at line {mark.line + 1}, column {mark.column + 1}"
        raise ValueError(f"it is not valid YAML: {getattr(error, 'problem', None) or one_line(error)}{where}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"cannot read it: {getattr(error, 'strerror', None) or error}") from None
    if not isinstance(config, dict):
        raise ValueError("it is empty" if config is None else f"it holds a {type(config).__name__}, not a mapping")
    if not (run_dir / "tensorboard").is_dir() or "algorithm" not in config:
        return None
    env, algorithm, seed = config.get("env"), config.get("algorithm"), config.get("seed")
    if not isinstance(env, dict) or not isinstance(env.get("scenario"), str):
        raise ValueError(f"its env.scenario is missing or not a name (env: {env!r})")
    if not isinstance(algorithm, dict) or not isinstance(algorithm.get("name"), str):
        raise ValueError(f"its algorithm.name is missing or not a name (algorithm: {algorithm!r})")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"its seed is missing or not an integer (seed: {seed!r})")
    return Run(run_dir, env["scenario"], algorithm["name"], seed, config)


def find_runs(roots: list[Path]) -> list[Run]:
    """The runs below ``roots`` (directories with ``.hydra/config.yaml`` and ``tensorboard/``), each once.

    A run whose config cannot be read, or lacks what the report groups by, is skipped with a warning naming the
    file: one damaged run does not end the report.

    Examples:
        >>> find_runs([Path("runs/nowhere")])
        []
    """
    runs: dict[Path, Run] = {}
    for root in roots:
        for config_path in sorted(root.rglob(".hydra/config.yaml")):
            run_dir = config_path.parent.parent
            if run_dir.resolve() in runs:  # found again under another of the given paths
                continue
            try:
                run = _run_of(run_dir, config_path)
            except ValueError as error:
                logger.warning("skipped the run %s: %s: %s", run_dir, config_path, error)
                continue
            if run is not None:
                runs[run_dir.resolve()] = run
    return list(runs.values())


def load_scalars(run: Run) -> Run:
    """``run`` with the scalars of its TensorBoard event files, in step order; none (with a warning naming the
    run) when they are missing or unreadable."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run.path / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    if not events.Tags().get("scalars"):
        logger.warning("%s has no scalars in %s (no or unreadable event files): its curves and table row are "
                       "empty but for a fresh evaluation", run.path, run.path / "tensorboard")
    for tag in events.Tags().get("scalars", []):
        values = events.Scalars(tag)
        steps = np.array([v.step for v in values], dtype=np.int64)
        data = np.array([v.value for v in values], dtype=np.float64)
        order = np.argsort(steps, kind="stable")
        run.scalars[tag] = (steps[order], data[order])
    return run


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (the paper's curves are smoothed); the first points average what exists.

    Examples:
        >>> smooth(np.array([0.0, 2.0, 4.0, 6.0]), 2).tolist()
        [0.0, 1.0, 3.0, 5.0]
    """
    if window <= 1 or values.size == 0:
        return values
    sums = np.convolve(values, np.ones(window))[: values.size]  # sum of the last `window` points (fewer at first)
    return sums / np.minimum(np.arange(1, values.size + 1), window)


def _on_grid(curves: list[tuple[np.ndarray, np.ndarray]], grid: np.ndarray) -> np.ndarray:
    """``[seeds, len(grid)]``: each seed's curve interpolated on ``grid``, NaN past its last logged step."""
    stacked = []
    for steps, values in curves:
        inside = grid <= steps[-1]
        row = np.full(grid.shape, np.nan)
        row[inside] = np.interp(grid[inside], steps, values)
        stacked.append(row)
    return np.vstack(stacked)


def seed_band(
    curves: list[tuple[np.ndarray, np.ndarray]], grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, lowest and highest value over seeds at each ``grid`` step (seeds that have reached it): the envelope
    that :func:`iqm_band` (what the figures draw) lies within.

    Min and max are values some seed took, so the envelope never leaves the metric's range (success in [0, 1],
    counts ≥ 0), unlike a t-interval around the mean of a few seeds.

    Examples:
        >>> grid = np.array([0.0, 1.0])
        >>> mean, low, high = seed_band([(grid, np.array([1.0, 0.8])), (grid, np.array([1.0, 1.0]))], grid)
        >>> mean.tolist(), low.tolist(), high.tolist()
        ([1.0, 0.9], [1.0, 0.8], [1.0, 1.0])
    """
    data = _on_grid(curves, grid)
    return np.nanmean(data, axis=0), np.nanmin(data, axis=0), np.nanmax(data, axis=0)


def iqm_band(
    curves: list[tuple[np.ndarray, np.ndarray]], grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM over seeds at each ``grid`` step (the seeds that have reached it) and its 95% stratified-bootstrap
    interval: :func:`flock_torchrl.metrics.aggregate.iqm_curve`, the statistics of the table.

    The interval lies between the lowest and the highest seed (:func:`seed_band`), so inside the metric's range.

    Examples:
        >>> grid = np.array([0.0, 1.0])
        >>> value, low, high = iqm_band([(grid, np.array([1.0, 0.8])), (grid, np.array([1.0, 1.0]))], grid)
        >>> value.tolist(), low.tolist(), high.tolist()
        ([1.0, 0.9], [1.0, 0.8], [1.0, 1.0])
    """
    from flock_torchrl.metrics.aggregate import iqm_curve

    curve = iqm_curve(_on_grid(curves, grid))
    return curve.value, curve.low, curve.high


def episodes_to_threshold(steps: np.ndarray, values: np.ndarray, fraction: float = 0.9, window: int = 5) -> float:
    """First episode at which the smoothed curve reaches ``fraction`` of the way from its start to its end.

    Returns are negative, so "90% of the final return" is read as 90% of the improvement from the first
    logged value to the final one (the smoothed mean of the last ``window`` points).
    """
    if values.size < 2:
        return math.nan
    curve = smooth(values, window)
    start, final = curve[0], curve[-window:].mean()
    threshold = start + fraction * (final - start)
    reached = np.nonzero(curve >= threshold if final >= start else curve <= threshold)[0]
    return float(steps[reached[0]]) if reached.size else math.nan


def mean_return_until(steps: np.ndarray, values: np.ndarray, episodes: int = EARLY_EPISODES) -> float:
    """The mean logged training return over the first ``episodes`` episodes (the area under the early curve per
    episode, as the paper's Fig. 7 shows it); NaN if none was logged by then.

    Examples:
        >>> mean_return_until(np.array([5000, 10000, 15000]), np.array([-3.0, -1.0, 9.0]))
        -2.0
    """
    early = values[steps <= episodes]
    return float(early.mean()) if early.size else math.nan


def episodes_to_level(steps: np.ndarray, values: np.ndarray, level: float, window: int = 3) -> float:
    """First episode at which the smoothed curve reaches ``level`` (e.g. eval success 0.9); NaN if never."""
    if values.size == 0:
        return math.nan
    reached = np.nonzero(smooth(values, window) >= level)[0]
    return float(steps[reached[0]]) if reached.size else math.nan


BAND = "band: its 95% stratified-bootstrap interval, never beyond the lowest to highest seed"
LEGEND = "band: 95% bootstrap interval"
SAMPLE_EFFICIENCY = {"eval/success": "eval success", "eval/episode_return": "eval return"}


def scenario_figure(scenario: str, runs: list[Run], window: int) -> Figure:
    """The learning curves of one scenario, a panel per :data:`CURVES` tag: per algorithm the IQM over its
    seeds (each smoothed over ``window`` logged points) and its 95% bootstrap interval (:func:`iqm_band`).

    Examples:
        >>> steps = np.array([0, 100, 200])
        >>> run = Run(Path("r"), "free", "maddpg", 0, scalars={"eval/success": (steps, np.array([0.0, 0.5, 1.0]))})
        >>> scenario_figure("free", [run], window=1).axes[-1].get_title()
        'success'
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 7), layout="constrained")
    axes = fig.subplots(2, 3)
    for ax, (tag, label) in zip(axes.ravel(), CURVES.items()):
        for algorithm in sorted({r.algorithm for r in runs}):
            curves = [r.scalars[tag] for r in runs if r.algorithm == algorithm and tag in r.scalars]
            if not curves:
                continue
            curves = [(s, smooth(v, window)) for s, v in curves]
            grid = np.unique(np.concatenate([s for s, _ in curves]))
            value, low, high = iqm_band(curves, grid)
            (line,) = ax.plot(grid, value, label=f"{algorithm} (n={len(curves)})")
            ax.fill_between(grid, low, high, color=line.get_color(), alpha=0.25, linewidth=0)
        ax.set_title(label)
    _finish_axes(axes)
    fig.suptitle(f"scenario: {scenario} (line: IQM over seeds, {BAND}; moving average {window})")
    return fig


def _finish_axes(axes: np.ndarray) -> None:
    """Episode x-axes with grids on every visible panel, and one legend on the first panel that has lines."""
    from matplotlib.ticker import MaxNLocator

    for ax in axes.ravel():
        if ax.axison:
            ax.set_xlabel("episode")
            ax.xaxis.set_major_locator(MaxNLocator(5))
            ax.grid(alpha=0.3)
    drawn = [ax for ax in axes.ravel() if ax.lines]
    if drawn:
        drawn[0].legend(title=LEGEND, title_fontsize="small")


def plot_scenario(scenario: str, runs: list[Run], out_dir: Path, window: int) -> Path:
    """Writes :func:`scenario_figure` as ``learning_curves_<scenario>.png`` (and ``.svg``) into ``out_dir``.

    Raises:
        WriteFailedError: a figure cannot be written (it names the path); no partial image is left.
    """
    fig = scenario_figure(scenario, runs, window)
    path = out_dir / f"learning_curves_{scenario}.png"
    write_figure_atomically(fig, path, dpi=100)  # a full disk leaves no empty or partial image
    write_figure_atomically(fig, path.with_suffix(".svg"))
    return path


def sample_efficiency_figure(runs: list[Run]) -> Figure:
    """IQM eval success (top) and eval return (bottom) against episodes, a column per scenario, a line per
    algorithm with its 95% stratified-bootstrap band; the in-training evaluations as logged (no smoothing).

    With several scenarios a last column gives the success IQM over all of them, bootstrapped stratified by
    scenario (returns are not comparable across scenarios: no such panel for them).

    Examples:
        >>> steps = np.array([0, 100, 200])
        >>> run = Run(Path("r"), "free", "maddpg", 0, scalars={"eval/success": (steps, np.array([0.0, 0.5, 1.0]))})
        >>> [ax.get_title() for ax in sample_efficiency_figure([run, run]).axes]
        ['free: eval success', 'free: eval return']
    """
    from matplotlib.figure import Figure

    from flock_torchrl.metrics.aggregate import iqm_curve

    scenarios = sorted({r.scenario for r in runs})
    algorithms = sorted({r.algorithm for r in runs})
    columns = len(scenarios) + (len(scenarios) > 1)
    fig = Figure(figsize=(max(8.5, 4.5 * columns), 7), layout="constrained")
    axes = fig.subplots(2, columns, squeeze=False)
    colors = {name: f"C{i}" for i, name in enumerate(algorithms)}

    def draw(ax, grid: np.ndarray, curve, algorithm: str, n: int) -> None:
        ax.plot(grid, curve.value, color=colors[algorithm], label=f"{algorithm} (n={n})")
        ax.fill_between(grid, curve.low, curve.high, color=colors[algorithm], alpha=0.25, linewidth=0)

    for column, scenario in enumerate(scenarios):
        for row, (tag, label) in enumerate(SAMPLE_EFFICIENCY.items()):
            ax = axes[row, column]
            for algorithm in algorithms:
                curves = [r.scalars[tag] for r in runs
                          if r.scenario == scenario and r.algorithm == algorithm and tag in r.scalars]
                if curves:
                    grid = np.unique(np.concatenate([s for s, _ in curves]))
                    draw(ax, grid, iqm_curve(_on_grid(curves, grid)), algorithm, len(curves))
            ax.set_title(f"{scenario}: {label}")
    if len(scenarios) > 1:
        ax = axes[0, -1]
        for algorithm in algorithms:
            by_scenario = [[r.scalars["eval/success"] for r in runs if r.scenario == scenario
                            and r.algorithm == algorithm and "eval/success" in r.scalars] for scenario in scenarios]
            by_scenario = [curves for curves in by_scenario if curves]
            if by_scenario:
                grid = np.unique(np.concatenate([s for curves in by_scenario for s, _ in curves]))
                curve = iqm_curve([_on_grid(curves, grid) for curves in by_scenario])
                draw(ax, grid, curve, algorithm, sum(map(len, by_scenario)))
        ax.set_title("all scenarios: eval success\n(bootstrap stratified by scenario)")
        axes[1, -1].set_axis_off()
    _finish_axes(axes)
    fig.suptitle("sample efficiency: IQM over seeds of the in-training evaluations\n"
                 f"({BAND}; no smoothing)", fontsize="medium")
    return fig


def plot_sample_efficiency(runs: list[Run], out_dir: Path) -> Path | None:
    """Writes :func:`sample_efficiency_figure` as ``sample_efficiency.png`` into ``out_dir``, when some algorithm
    has two or more runs of a scenario with in-training evaluations (with one there is no interval and the figure
    would repeat the learning curves); ``None`` when it writes nothing.

    Raises:
        WriteFailedError: the figure cannot be written (it names the path); no partial image is left.
    """
    groups: dict[tuple[str, str], int] = {}
    for run in runs:
        if any(tag in run.scalars for tag in SAMPLE_EFFICIENCY):
            groups[run.scenario, run.algorithm] = groups.get((run.scenario, run.algorithm), 0) + 1
    if max(groups.values(), default=0) < 2:
        return None
    path = out_dir / "sample_efficiency.png"
    write_figure_atomically(sample_efficiency_figure(runs), path, dpi=100)
    return path


def evaluate_finals(
    runs: list[Run], episodes: int, seed: int, checkpoint: str = "last"
) -> dict[str, dict[str, dict[str, float]]]:
    """Evaluates every run's policy and both baselines on the same fresh episodes; returns the baselines.

    ``checkpoint`` picks ``last.pt`` or ``best.pt`` (the checkpoint the trainer kept by ``train.best_by``: by
    default the most quality-bar criteria on its validation episodes; a run without one uses ``last.pt``). A run
    without a readable checkpoint (missing, still being written, damaged) or whose env config does not build keeps
    its last in-training evaluation, with a warning naming it.
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from flock_torchrl.evaluation import baseline_policy, evaluate, load_policy
    from flock_torchrl.build import make_env
    from flock_torchrl.checkpoint import CheckpointError, load_checkpoint

    eval_cfg = OmegaConf.create({"episodes": episodes, "num_envs": episodes, "seed": seed})
    baselines: dict[str, dict[str, dict[str, float]]] = {}
    for run in runs:
        try:
            env_cfg = OmegaConf.create(run.config["env"])
            probe = make_env(env_cfg, num_envs=1, seed=seed, device="cpu")
        except (ValueError, TypeError, OmegaConfBaseException) as error:  # a config edited by hand, or damaged
            logger.warning("%s: its env config does not build (%s); using its last in-training evaluation",
                           run.path, one_line(error))
            continue
        try:
            path = run.path / "checkpoints" / f"{checkpoint}.pt"
            path = path if path.is_file() else run.path / "checkpoints" / "last.pt"
            policy = load_policy(load_checkpoint(path), probe)
            run.final = evaluate(policy, env_cfg, eval_cfg, "cpu")[0]
        except CheckpointError as error:
            logger.warning("%s: %s; using its last in-training evaluation", run.path, one_line(error))
        if run.scenario not in baselines:
            baselines[run.scenario] = {
                name: evaluate(baseline_policy(name, probe, seed), env_cfg, eval_cfg, "cpu")[0]
                for name in ("olfati_saber", "random")
            }
    return baselines


def _final(run: Run, key: str) -> float:
    if key in run.final:
        return run.final[key]
    series = run.scalars.get(f"eval/{key}")
    return float(series[1][-1]) if series is not None else math.nan


HIGHER_IS_BETTER = {"success": True, "episode_return": True, "connectivity": True, "ccbrr": False, "ccbro": False}
"""The final metrics the probability of improvement is given for, and which way is better (the contact counts:
lower). MDBRT and MDBRR (distances to the target and between robots) have no better way in every scenario."""
TABLE_CAPTION = "per scenario and algorithm: IQM over seeds (interquartile mean) [95% stratified-bootstrap interval]"


def summary_table(runs: list[Run], baselines: dict | None = None) -> str:
    """The Markdown table of a sweep: per scenario and algorithm the number of runs (``seeds``) and the IQM
    ``[lo, hi]`` of the episodes to convergence and of each final metric (:func:`_final`); the baselines' single
    evaluation; the PER-MADDPG / MADDPG ratios of the IQM episodes; and, per scenario with two algorithms, lines
    ``probability of improvement P(a > b) = p [lo, hi]`` (``<`` for the contact counts, where lower is better).

    A metric some runs of a group lack is the IQM of the others, with their count: ``0.950 [0.900, 1.000] (n=2)``.

    Examples:
        >>> steps = np.array([0, 100])
        >>> runs = [Run(Path(f"r{s}"), "free", a, s, scalars={"eval/success": (steps, np.array([0.0, v]))})
        ...         for a, v in (("maddpg", 0.5), ("per_maddpg", 1.0)) for s in (0, 1)]
        >>> table = summary_table(runs)
        >>> [line for line in table.splitlines() if "| per_maddpg |" in line][0].split(" | ")[6]
        '1.000 [1.000, 1.000]'
        >>> [line for line in table.splitlines() if "success:" in line]
        ['- free, success: probability of improvement P(per_maddpg > maddpg) = 1.00 [1.00, 1.00]']
    """
    from flock_torchrl.metrics.aggregate import iqm_interval

    caption = TABLE_CAPTION + ("; baselines: one evaluation, no interval" if baselines else "")
    rows = [caption, "", f"| scenario | policy | seeds | episodes to 90% | episodes to success {SUCCESS_LEVEL} | "
            f"train return, first {EARLY_EPISODES:,} episodes | " + " | ".join(FINAL_KEYS) + " |",
            "|---" * (6 + len(FINAL_KEYS)) + "|"]
    ratios, improvements, bar_lines = [], [], []
    for scenario in sorted({r.scenario for r in runs}):
        episodes: dict[str, tuple[float, float]] = {}
        algorithms = sorted({r.algorithm for r in runs if r.scenario == scenario})
        for algorithm in algorithms:
            group = [r for r in runs if r.scenario == scenario and r.algorithm == algorithm]
            to_90 = iqm_interval([episodes_to_threshold(*r.scalars["train/episode_return"])
                                  for r in group if "train/episode_return" in r.scalars])
            to_level = iqm_interval([_episodes_to_success(r) for r in group])
            early = iqm_interval([_early_return(r) for r in group])
            episodes[algorithm] = (to_90.value, to_level.value)
            finals = [_interval_text(iqm_interval([_final(r, k) for r in group]), len(group)) for k in FINAL_KEYS]
            rows.append(f"| {scenario} | {algorithm} | {len(group)} | {_interval_text(to_90, len(group), 0)} | "
                        f"{_interval_text(to_level, len(group), 0)} | {_interval_text(early, len(group), 2)} | "
                        + " | ".join(finals) + " |")
        for name, metrics in (baselines or {}).get(scenario, {}).items():
            rows.append(f"| {scenario} | {name} | - | - | - | - | "
                        + " | ".join(f"{metrics[k]:.3f}" for k in FINAL_KEYS) + " |")
        if "maddpg" in episodes and "per_maddpg" in episodes:
            per, base = episodes["per_maddpg"], episodes["maddpg"]
            ratios.append(f"| {scenario} | {_ratio(per[0], base[0])} | {_ratio(per[1], base[1])} |")
        improvements += _improvement_lines(scenario, [r for r in runs if r.scenario == scenario], algorithms)
        bar_lines += _bar_lines(scenario, [r for r in runs if r.scenario == scenario], algorithms,
                                (baselines or {}).get(scenario, {}).get("olfati_saber"))
    table = "\n".join(rows)
    if ratios:
        table += (f"\n\n| scenario | PER-MADDPG / MADDPG IQM episodes to 90% | ... to success {SUCCESS_LEVEL} |"
                  "\n|---|---|---|\n" + "\n".join(ratios))
    if improvements:
        table += ("\n\nprobability of improvement over seeds [95% stratified-bootstrap interval]: P(a > b) for "
                  "success, return and connectivity, P(a < b) for the contact counts (lower is better)\n\n"
                  + "\n".join(improvements))
    if bar_lines:
        table += ("\n\nthe quality bar on the same fresh episodes (success, CCBRR, CCBRO no higher than "
                  "Olfati-Saber's, connectivity): runs meeting all four criteria, and at least three\n\n"
                  + "\n".join(bar_lines))
    return table


def _bar_lines(scenario: str, runs: list[Run], algorithms: list[str], controller: dict[str, float] | None
               ) -> list[str]:
    """``- <scenario>, <algorithm>: whole bar k/n, >= 3 of 4 criteria m/n (criteria met by seed: ...)`` for the
    runs evaluated on fresh episodes (``run.final``), against the controller's metrics on the same episodes.
    Nothing without the controller's evaluation (``--eval-episodes 0``)."""
    from flock_torchrl.metrics.quality_bar import QualityBar

    if controller is None:
        return []
    lines = []
    for algorithm in algorithms:
        group = sorted((r for r in runs if r.algorithm == algorithm and r.final), key=lambda r: r.seed)
        if not group:
            continue
        met = [sum(QualityBar.for_flock(_n_robots(r)).criteria(r.final, controller, scenario).values())
               for r in group]
        by_seed = ", ".join(f"{r.seed}: {m}" for r, m in zip(group, met))
        lines.append(f"- {scenario}, {algorithm}: whole bar {sum(m == 4 for m in met)}/{len(group)}, >= 3 of 4 "
                     f"criteria {sum(m >= 3 for m in met)}/{len(group)} (criteria met by seed: {by_seed})")
    return lines


def _improvement_lines(scenario: str, runs: list[Run], algorithms: list[str]) -> list[str]:
    """``- <scenario>, <metric>: probability of improvement P(a > b) = p [lo, hi]`` per pair of ``algorithms``
    (per_maddpg first) and :data:`HIGHER_IS_BETTER` metric both have values of."""
    from flock_torchrl.metrics.aggregate import probability_of_improvement_interval

    ordered = sorted(algorithms, key=lambda name: (name != "per_maddpg", name))
    lines = []
    metrics = [(key, functools.partial(_final, key=key), higher) for key, higher in HIGHER_IS_BETTER.items()]
    metrics.append((f"train return over the first {EARLY_EPISODES:,} episodes", _early_return, True))
    for first, second in itertools.combinations(ordered, 2):
        for key, value, higher in metrics:
            x, y = ([value(r) for r in runs if r.algorithm == name] for name in (first, second))
            p = probability_of_improvement_interval(x, y, higher_is_better=higher)
            if math.isnan(p.value):
                continue
            sign, note = (">", "") if higher else ("<", " (lower is better)")
            lines.append(f"- {scenario}, {key}{note}: probability of improvement P({first} {sign} {second}) = "
                         f"{p.value:.2f} [{p.low:.2f}, {p.high:.2f}]")
    return lines


def _n_robots(run: Run) -> int:
    """The flock size of a run's env config (the simulator's default where the config does not set it)."""
    from omegaconf import OmegaConf

    from flock_torchrl.build import flocking_config

    return flocking_config(OmegaConf.create(run.config["env"])).n_robots


def _ratio(a: float, b: float) -> str:
    """``a / b`` to two digits; ``n/a`` where either is missing (a curve that never got there) or ``b`` is 0."""
    return f"{a / b:.2f}" if math.isfinite(a) and math.isfinite(b) and b != 0 else "n/a"


def _early_return(run: Run) -> float:
    series = run.scalars.get("train/episode_return")
    return mean_return_until(*series) if series is not None else math.nan


def _episodes_to_success(run: Run) -> float:
    series = run.scalars.get("eval/success")
    return episodes_to_level(*series, SUCCESS_LEVEL) if series is not None else math.nan


def _interval_text(interval, runs: int, digits: int = 3) -> str:
    """``value [low, high]`` of an :class:`~flock_torchrl.metrics.aggregate.Interval`; ``(n=k)`` when it is over
    fewer than the group's ``runs``; ``n/a`` over none."""
    if interval.n == 0:
        return "n/a"
    text = f"{interval.value:.{digits}f} [{interval.low:.{digits}f}, {interval.high:.{digits}f}]"
    return text if interval.n == runs else f"{text} (n={interval.n})"


def _check_output(path: Path, option: str, *, directory: bool) -> None:
    """Refuses, before any work, an output that cannot be written: a file where a directory goes (or the other
    way round), or a path below a file."""
    if path.exists() and path.is_dir() != directory:
        fail(f"{option} {str(path)!r} is a {'file' if directory else 'directory'}, not a "
             f"{'directory' if directory else 'file'}")
    for ancestor in path.absolute().parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                fail(f"{option} {str(path)!r} is below {str(ancestor)!r}, which is a file, not a directory")
            return


def main(argv: list[str] | None = None) -> None:
    """``flock-report``: see the module docstring. A bad input ends it with one line on stderr and status 2.

    Examples:
        >>> main(["runs/nowhere"])  # prints "error: 'runs/nowhere' does not exist" on stderr
        Traceback (most recent call last):
        ...
        SystemExit: 2
    """
    parser = argparse.ArgumentParser(prog="flock-report", description=__doc__.split("\n")[0])
    parser.add_argument("paths", nargs="+", type=Path, help="sweep or run directories")
    parser.add_argument("--out", type=Path, default=Path("docs/figures"), help="figure directory")
    parser.add_argument("--table", type=Path, default=None, help="write the Markdown table here")
    parser.add_argument("--window", type=positive_int, default=10,
                        help="moving-average window, >= 1 (logged points; 1: no smoothing)")
    parser.add_argument("--eval-episodes", type=non_negative_int, default=200,
                        help="fresh episodes to evaluate each final policy and the baselines on (0: use the "
                             "runs' last in-training evaluation, no baselines)")
    parser.add_argument("--eval-seed", type=non_negative_int, default=123, help="env seed of those episodes, >= 0")
    parser.add_argument("--checkpoint", choices=("last", "best"), default="last",
                        help="which policy of each run to evaluate: the final one or best.pt")
    args = parser.parse_args(argv)
    show_warnings()
    for path in args.paths:  # a typo is told, not read as a sweep without runs
        if not path.is_dir():
            fail(f"{str(path)!r} {'is not a directory' if path.exists() else 'does not exist'}")
    _check_output(args.out, "--out", directory=True)
    if args.table:
        _check_output(args.table, "--table", directory=False)
    import matplotlib

    matplotlib.use("Agg")
    runs = [load_scalars(r) for r in find_runs(args.paths)]
    if not runs:
        fail(f"no runs (directories with .hydra/config.yaml and tensorboard/) under "
             f"{', '.join(repr(str(p)) for p in args.paths)}")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as error:  # a read-only parent, ...
        fail(f"cannot create --out {str(args.out)!r}: {error.strerror or error}")
    try:
        for scenario in sorted({r.scenario for r in runs}):
            path = plot_scenario(scenario, [r for r in runs if r.scenario == scenario], args.out, args.window)
            print(f"wrote {path}")
        path = plot_sample_efficiency(runs, args.out)
        if path is not None:
            print(f"wrote {path}")
        baselines = (evaluate_finals(runs, args.eval_episodes, args.eval_seed, args.checkpoint)
                     if args.eval_episodes > 0 else None)
        table = summary_table(runs, baselines)
        if args.table:
            write_text_atomically(args.table, table + "\n", what="table")
    except WriteFailedError as error:
        fail(error)
    print(table)


if __name__ == "__main__":
    main()
