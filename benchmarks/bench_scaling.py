"""How the task and its costs scale with the number of robots N (3, 6, 10, 20, 50 by default).

For each N, in one run:

* ``goal_radius``: ρ_g(N) (:attr:`flock_torchrl.envs.FlockingConfig.goal_radius`) and the obstacles' target clearance;
* ``env_steps_per_s``: ``FlockingEnv(num_envs=1024, scenario="static", n_robots=N)`` stepped through TorchRL's
  ``step_and_maybe_reset`` with a fixed random action (env-steps/s = envs × steps / CPU second, median of the
  repeats), and the ratio to N = 3 in the same run; ``local_env_steps_per_s`` the same with the local observation
  of ``model=local`` (``observed_neighbours=6``);
* ``round_ms``: one update round of the composed training config (``MADDPGTrainer.update_round``: N prioritized
  batches of 1024, N critic and actor steps, priority updates, soft update) at ``env.n_robots=N``, median over
  rounds after a short fill of a ``--capacity`` buffer (smaller than training's 1e6, whose storage would not fit
  in memory at N = 20), and the ratio to N = 3;
* ``set_round_ms``: the same for the shared set policy's recipe (``model=deepsets algorithm.batch_size=512``: one
  DeepSets actor and one pooled critic for all robots, N prioritized batches of 512);
* ``local_round_ms``: the same for ``model=local`` (the set actor on the local observation, a critic over each
  robot's 6 nearest robots, one joint step on 512 samples x N robots), and its ratio to N = 6 and to the MLPs' round
  at the same N. The MLPs' and the pooled set policy's rounds are measured up to ``--full-max`` robots (their replay
  at N = 50 would need 4.5 GB even at ``--capacity``);
* the Olfati-Saber controller's metrics on ``free`` and ``static`` (fresh episodes of ``--eval-seed``).

One torch thread; the clock is the process CPU time (``time.process_time``), which other jobs on a shared machine do
not inflate by descheduling this one.

Usage::

    python benchmarks/bench_scaling.py                      # writes benchmarks/results/scaling.json
    python benchmarks/bench_scaling.py --robots 3 6 --episodes 50 --rounds 10 --out /tmp/scaling.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.hydra_app import compose
from flock_torchrl.metrics.episode import episode_metrics
from flock_torchrl.policies import OlfatiSaberController

RESULTS = Path(__file__).parent / "results" / "scaling.json"
METRICS = ("success", "ccbrr", "ccbro", "connectivity")
SET_RECIPE = ("model=deepsets", "algorithm.batch_size=512")  # the shared set policy's training recipe
LOCAL_RECIPE = ("model=local",)  # the swarm model: its conf/model/local.yaml holds the whole recipe


def env_steps_per_second(n_robots: int, num_envs: int, steps: int, repeats: int,
                         observed_neighbours: int | None = None) -> float:
    """Median env-steps per CPU second of the collector's loop at ``num_envs``."""
    env = FlockingEnv(num_envs=num_envs, scenario="static", n_robots=n_robots, seed=0,
                      observed_neighbours=observed_neighbours)
    td = env.reset()
    action = env.full_action_spec.rand()
    rates = []
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(steps):
            td.update(action)
            _, td = env.step_and_maybe_reset(td)
        rates.append(num_envs * steps / (time.process_time() - start))
    return statistics.median(rates)


def round_milliseconds(n_robots: int, rounds: int, capacity: int, overrides: tuple[str, ...] = ()) -> float:
    """Median CPU milliseconds of ``MADDPGTrainer.update_round`` at ``n_robots``, after a minimal buffer fill."""
    from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer

    cfg = compose([f"env.n_robots={n_robots}", f"replay.capacity={capacity}", "logger=none", "train.progress=false",
                   "num_threads=1", *overrides])
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = MADDPGTrainer(cfg, Path(run_dir))
        while len(trainer.buffer) < cfg.algorithm.batch_size:
            trainer.collect_step()
        times = []
        for _ in range(rounds + 2):  # the first two warm up allocations and Adam state
            start = time.process_time()
            trainer.update_round()
            times.append(time.process_time() - start)
    return statistics.median(times[2:]) * 1e3


def controller_metrics(n_robots: int, scenario: str, episodes: int, seed: int) -> dict[str, float]:
    env = FlockingEnv(num_envs=episodes, scenario=scenario, n_robots=n_robots, seed=seed)
    with torch.no_grad():
        rollout = env.rollout(env.config.max_steps, OlfatiSaberController(env.config), break_when_any_done=False)
    metrics = episode_metrics(rollout, env.config)
    return {key: round(metrics[key], 4) for key in METRICS}


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else round(a / b, 3)


def add_ratios(rows: list[dict]) -> None:
    """Each cost over the first row's (N = 3), the local round over N = 6's and over the MLPs' round at its N."""
    first = rows[0]
    six = next((row for row in rows if row["n_robots"] == 6), first)
    for row in rows:
        row["env_ratio_to_first"] = _ratio(row["env_steps_per_s"], first["env_steps_per_s"])
        row["round_ratio_to_first"] = _ratio(row["round_ms"], first["round_ms"])
        row["set_round_ratio_to_first"] = _ratio(row["set_round_ms"], first["set_round_ms"])
        row["local_round_ratio_to_n6"] = _ratio(row["local_round_ms"], six["local_round_ms"])
        row["local_round_ratio_to_mlp"] = _ratio(row["local_round_ms"], row["round_ms"])


def _cell(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def print_costs(rows: list[dict], num_envs: int) -> None:
    first = rows[0]["n_robots"]
    print(f"| N | ρ_g(N) | env-steps/s ({num_envs} envs) | × N={first} | local obs. env-steps/s | ms / round (MLPs) "
          f"| × N={first} | ms / round (pooled set policy) | × N={first} | ms / round (model=local) | × N=6 | × MLPs |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['n_robots']} | {r['goal_radius']:.3f} | {r['env_steps_per_s']:,} | {r['env_ratio_to_first']:.2f} | "
              f"{r['local_env_steps_per_s']:,} | {_cell(r['round_ms'], '.1f')} | {_cell(r['round_ratio_to_first'], '.2f')} | "
              f"{_cell(r['set_round_ms'], '.1f')} | {_cell(r['set_round_ratio_to_first'], '.2f')} | "
              f"{r['local_round_ms']:.1f} | {r['local_round_ratio_to_n6']:.2f} | "
              f"{_cell(r['local_round_ratio_to_mlp'], '.2f')} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[3, 6, 10, 20, 50])
    parser.add_argument("--full-max", type=int, default=20,
                        help="the largest N at which the MLPs' and the pooled set policy's rounds are measured")
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=60, help="env steps per repeat (one episode)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=20, help="timed update rounds per N")
    parser.add_argument("--capacity", type=int, default=50_000,
                        help="replay capacity of the round timing (the storage is allocated at once: 1e6 transitions "
                             "of 20 robots would take ~18 GB)")
    parser.add_argument("--episodes", type=int, default=200, help="controller episodes per N and scenario")
    parser.add_argument("--eval-seed", type=int, default=8080, help="env seed of the controller's episodes")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    torch.set_num_threads(1)

    rows = []
    for n in args.robots:
        config = FlockingEnv(num_envs=1, scenario="static", n_robots=n).config
        full = n <= args.full_max
        row = {
            "n_robots": n,
            "goal_radius": round(config.goal_radius, 4),
            "target_clearance": round(config.target_clearance, 4),
            "env_steps_per_s": round(env_steps_per_second(n, args.num_envs, args.steps, args.repeats)),
            "local_env_steps_per_s": round(env_steps_per_second(n, args.num_envs, args.steps, args.repeats, 6)),
            "round_ms": round(round_milliseconds(n, args.rounds, args.capacity), 2) if full else None,
            "set_round_ms": round(round_milliseconds(n, args.rounds, args.capacity, SET_RECIPE), 2) if full else None,
            "local_round_ms": round(round_milliseconds(n, args.rounds, args.capacity, LOCAL_RECIPE), 2),
            "controller": {s: controller_metrics(n, s, args.episodes, args.eval_seed) for s in ("free", "static")},
        }
        rows.append(row)
        print(f"N={n} done", file=sys.stderr)
    add_ratios(rows)
    print_costs(rows, args.num_envs)
    print("\n| N | scenario | success | CCBRR | CCBRO | connectivity |  (Olfati-Saber)")
    print("|---:|---|---:|---:|---:|---:|")
    for row in rows:
        for scenario, m in row["controller"].items():
            print(f"| {row['n_robots']} | {scenario} | {m['success']:.3f} | {m['ccbrr']:.2f} | {m['ccbro']:.2f} | "
                  f"{m['connectivity']:.3f} |")
    payload = {
        "benchmark": "scaling",
        "settings": vars(args) | {"out": str(args.out), "threads": 1, "clock": "cpu"},
        "torch": torch.__version__,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(payload, indent=1))


if __name__ == "__main__":
    main()
