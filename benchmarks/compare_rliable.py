"""flock-report's statistics against rliable's own, on the same score matrices.

``flock_torchrl.metrics.aggregate`` computes the IQM, the probability of improvement and their stratified-bootstrap
intervals with SciPy (rliable is not a dependency: see that module's docstring). This script runs both on
synthetic scores and on a sweep's final in-training evaluations, and prints the two side by side: the point
estimates must agree exactly, the intervals to within resampling noise (different generators).

It needs a Python with ``rliable`` (which pulls arch, pandas, statsmodels, seaborn), kept apart from the project's
environment, and loads the statistics module by its path, so torch is not needed there::

    python -m venv /tmp/rl && /tmp/rl/bin/pip install rliable "pandas<3"   # arch 7.2 breaks with pandas 3
    /tmp/rl/bin/python benchmarks/compare_rliable.py --sweep runs/paper20k

Writes ``benchmarks/results/rliable_agreement.json``.
"""
from __future__ import annotations

import argparse
import ast
import importlib.util
import json
import re
import sys
from pathlib import Path

import numpy as np
from rliable import library as rly
from rliable import metrics

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "rliable_agreement.json"
METRICS = ("success", "episode_return", "ccbrr")
SCENARIOS = ("free", "static", "dynamic")


def load_aggregate():
    """``flock_torchrl/metrics/aggregate.py`` as a module, without importing the package (and torch)."""
    spec = importlib.util.spec_from_file_location("aggregate", ROOT / "flock_torchrl" / "metrics" / "aggregate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["aggregate"] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


def sweep_scores(sweep: Path, metric: str, algorithm: str) -> np.ndarray:
    """``[seeds, scenarios]``: each run's final in-training evaluation of ``metric`` (its train.log)."""
    columns = []
    for scenario in SCENARIOS:
        column = []
        for log in sorted(sweep.glob(f"{algorithm}_{scenario}_seed*_*/train.log"),
                          key=lambda p: int(re.search(r"_seed(\d+)_", str(p)).group(1))):
            final = re.search(r"final evaluation: (\{.*\})", log.read_text())
            column.append(ast.literal_eval(final.group(1))[metric])
        columns.append(column)
    return np.array(columns).T


def compare(aggregate, x: np.ndarray, y: np.ndarray, reps: int) -> dict:
    tasks_x, tasks_y = [x[:, t] for t in range(x.shape[1])], [y[:, t] for t in range(y.shape[1])]
    ours_iqm = aggregate.iqm_interval(tasks_x)
    ours_poi = aggregate.probability_of_improvement_interval(tasks_x, tasks_y)
    _, iqm_ci = rly.get_interval_estimates({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps)
    _, poi_ci = rly.get_interval_estimates(
        {"xy": (x, y)}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=reps)
    return {
        "iqm": {"ours": [ours_iqm.value, ours_iqm.low, ours_iqm.high],
                "rliable": [float(metrics.aggregate_iqm(x)), *map(float, iqm_ci["x"][:, 0])]},
        "probability_of_improvement": {
            "ours": [ours_poi.value, ours_poi.low, ours_poi.high],
            "rliable": [float(metrics.probability_of_improvement(x, y)), *map(float, poi_ci["xy"][:, 0])]},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sweep", type=Path, help="a sweep of per_maddpg and maddpg over free, static, dynamic")
    parser.add_argument("--reps", type=int, default=5000, help="rliable's bootstrap resamples")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    aggregate = load_aggregate()
    rng = np.random.default_rng(0)
    cases = {"synthetic normal 10x3": (rng.normal(size=(10, 3)), rng.normal(0.3, 1.0, size=(10, 3))),
             "synthetic with ties 10x3": (rng.integers(0, 4, (10, 3)).astype(float),
                                          rng.integers(0, 4, (10, 3)).astype(float))}
    if args.sweep:
        for metric in METRICS:
            cases[f"{args.sweep.name} final {metric}, per_maddpg vs maddpg"] = (
                sweep_scores(args.sweep, metric, "per_maddpg"), sweep_scores(args.sweep, metric, "maddpg"))
    rows = {name: compare(aggregate, x, y, args.reps) for name, (x, y) in cases.items()}
    print("| scores | IQM ours [95%] | IQM rliable [95%] | P(X > Y) ours [95%] | P(X > Y) rliable [95%] |")
    print("|---|---|---|---|---|")
    for name, row in rows.items():
        cells = [f"{v[0]:.6f} [{v[1]:.4f}, {v[2]:.4f}]" for stat in row.values() for v in stat.values()]
        print(f"| {name} | " + " | ".join(cells) + " |")
    args.out.write_text(json.dumps({"benchmark": "rliable_agreement", "reps": args.reps, "cases": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
