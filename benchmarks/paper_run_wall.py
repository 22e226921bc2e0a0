"""The wall time of one whole ``flock-train`` run, measured end to end (logging, evaluations, checkpoints).

Runs ``python -m flock_torchrl.train`` with the given Hydra overrides (the default config is the paper's
60,000-episode run) in a fresh process, and records its wall time, the CPU time of the process tree, its peak
memory and the run's final evaluation. With ``--projection PATH`` (a ``train_throughput.py`` JSON) the measured
wall time is set beside that benchmark's projection of the same run, as a ratio. Before and after the run it
times a host probe (``update_floor.py``'s bare plain-torch MADDPG update round, one thread): the speed of this
shared host varies from day to day by more than the differences measured here, so a projection made at another
time is compared through the probe against ``update_floor.py``'s bare round of that time.

Usage::

    python benchmarks/paper_run_wall.py algorithm.update_mode=batched   # ~16 min on the 2-core CPU machine
    python benchmarks/paper_run_wall.py experiment=smoke --out /tmp/w.json   # seconds
"""

from __future__ import annotations

import argparse
import ast
import json
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # update_floor, run as a script
import update_floor  # noqa: E402

from flock_torchrl.hydra_app import compose  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "paper_run_wall.json"
GOAL_MINUTES = 9.0  # for the paper's 60,000 episodes
PAPER_EPISODES = 60_000
FINAL = re.compile(r"final evaluation: (\{.*\})")


def final_evaluation(log: Path) -> dict | None:
    """The metrics of the run's last ``final evaluation`` line in its ``train.log``, if any."""
    found = FINAL.findall(log.read_text()) if log.exists() else []
    return ast.literal_eval(found[-1]) if found else None


def host_probe(rounds: int) -> float:
    """Median CPU milliseconds of ``update_floor.py``'s bare update round, at that script's default shapes."""
    torch.set_num_threads(1)
    settings = update_floor.parse_args([])
    bare = update_floor.build(settings)["bare"]
    return 1e3 * update_floor.time_interleaved({"bare": bare}, rounds, settings.block_size, settings.warmup)["bare"]


def run(overrides: list[str], run_dir: Path) -> dict:
    """Times one training process; its output goes to ``run_dir/stdout.log``."""
    command = [sys.executable, "-m", "flock_torchrl.train", *overrides, f"hydra.run.dir={run_dir}"]
    run_dir.mkdir(parents=True, exist_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    with open(run_dir / "stdout.log", "w") as output:
        completed = subprocess.run(command, stdout=output, stderr=subprocess.STDOUT, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if completed.returncode != 0:
        raise SystemExit(f"flock-train exited with {completed.returncode}; see {run_dir / 'stdout.log'}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {
        "command": "flock-train " + " ".join(overrides), "wall_s": wall, "wall_min": wall / 60, "cpu_s": cpu,
        "cpu_min": cpu / 60, "max_rss_mb": after.ru_maxrss / 1024,
        "final_evaluation": final_evaluation(run_dir / "train.log"),
    }


def _goal(met: bool | None) -> str:
    if met is None:
        return f"≤ {GOAL_MINUTES:g} min is for {PAPER_EPISODES:,} episodes"
    return f"≤ {GOAL_MINUTES:g} min: {'met' if met else 'NOT met'}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of flock-train")
    parser.add_argument("--run-dir", type=Path, default=None, help="the run's directory (default: a temporary one)")
    parser.add_argument("--projection", type=Path, default=None, help="a train_throughput.py JSON to compare with")
    parser.add_argument("--probe-rounds", type=int, default=100, help="host probe rounds before and after (0: none)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    episodes = int(compose(args.overrides).train.episodes)  # a wrong override fails here, before the run
    probe = {"before_ms": host_probe(args.probe_rounds)} if args.probe_rounds else {}
    with tempfile.TemporaryDirectory() as scratch:
        result = run(list(args.overrides), args.run_dir or Path(scratch) / "run")
    if probe:
        probe["after_ms"] = host_probe(args.probe_rounds)
    result["host_probe"] = probe
    paper_length = episodes == PAPER_EPISODES
    result.update({"benchmark": "paper_run_wall", "machine": platform.processor() or platform.machine(),
                   "date": time.strftime("%Y-%m-%d"), "episodes": episodes, "goal_wall_min": GOAL_MINUTES,
                   "goal_met": result["wall_min"] <= GOAL_MINUTES if paper_length else None})
    if args.projection is not None:
        projected = json.loads(args.projection.read_text())["projection"]["ours"]["wall"]["total_min"]
        result.update({"projected_wall_min": projected, "measured_over_projected": result["wall_min"] / projected})
    print(f"| run | wall min | CPU min | peak RSS MB | goal |\n|---|---:|---:|---:|---|\n"
          f"| `{result['command']}` | {result['wall_min']:.2f} | {result['cpu_min']:.2f} | "
          f"{result['max_rss_mb']:.0f} | {_goal(result['goal_met'])} |")
    if "projected_wall_min" in result:
        print(f"projected by train_throughput: {result['projected_wall_min']:.2f} min "
              f"(measured / projected {result['measured_over_projected']:.2f})")
    if probe:
        print(f"host probe (bare update round): {probe['before_ms']:.2f} ms before, {probe['after_ms']:.2f} ms after")
    if result["final_evaluation"]:
        print("final evaluation:", {k: v for k, v in result["final_evaluation"].items() if k != "episode_return_per_robot"})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
