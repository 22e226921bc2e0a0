"""Replay cost: RankBasedSampler (exact default, lagged) vs TorchRL's C++ PrioritizedSampler and RandomSampler.

For each capacity the storage is full (3-robot joint transitions, as the flocking env writes them) and
every sampler runs the loop of prioritized training with batch 1024:

* sampler level: ``index, info = sampler.sample(storage, 1024)`` then
  ``sampler.update_priority(index, |δ|)`` (the RandomSampler has no update);
* buffer level: ``td = rb.sample()`` on a ``TensorDictReplayBuffer`` (storage gather included), a
  ``[1024, 3]`` per-agent ``td_error`` written into it, then ``rb.update_tensordict_priority(td)``.

The samplers alternate in blocks within one run so that machine noise hits them alike; each one runs
``blocks × iters`` loops per capacity, which covers ``blocks × iters / rerank_every`` re-rank periods of
the lagged mode, so the MEAN includes the amortized cost of periodic re-ranking (and of the exact mode's
merges); medians are reported too. Times are thread CPU time (``time.thread_time``: immune to other
processes taking the core; wall-clock times are in the JSON too). One thread (``torch.set_num_threads``),
pinned to one CPU (``--cpu``). Ratios are against TorchRL's ``PrioritizedSampler(alpha=0.7, beta=0.5)``
measured in the same run.

The lag of the lagged mode is measured too (``lag_bias``): in the training pattern (sample, then update
the sampled slots, 3 agents per round), a sampled slot is boosted to the top (or the top slot demoted to
zero) and the samples drawn before the ranking shows it are counted.

Usage::

    python benchmarks/bench_replay.py                    # capacities 1e4 1e5 1e6, writes benchmarks/results/replay.json
    python benchmarks/bench_replay.py --quick --out /tmp/replay.json
    python benchmarks/bench_replay.py --capacities 1000000 --blocks 40
    python benchmarks/bench_replay.py --lag-only --out /tmp/lag.json      # just the lagged mode's lag
    # before/after a change, in the same run: an older replay package's samplers run as before_rank_*
    git archive <rev> flock_torchrl/replay | tar -x -C /tmp/old
    python benchmarks/bench_replay.py --baseline /tmp/old/flock_torchrl/replay --capacities 1e4 1e6 --blocks 10
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import tensordict
import torch
import torchrl
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler, RandomSampler, Sampler

from flock_torchrl.replay import RankBasedSampler

RESULTS = Path(__file__).parent / "results" / "replay.json"
REFERENCE = "torchrl_prioritized"
ALPHA, BETA = 0.7, 0.5
LAGGED = 100  # conf/replay/rank.yaml's rerank_every
# The goals, at the largest capacity, on the sampler-level sample + update mean (medians reported too).
GOALS = {"rank_exact": 1.5, "rank_lagged": 1.0}

SAMPLERS: dict[str, Callable[[int], Sampler]] = {
    "rank_exact": lambda capacity: RankBasedSampler(capacity, alpha=ALPHA, beta=BETA),
    "rank_lagged": lambda capacity: RankBasedSampler(capacity, alpha=ALPHA, beta=BETA, rerank_every=LAGGED),
    REFERENCE: lambda capacity: PrioritizedSampler(capacity, alpha=ALPHA, beta=BETA),
    "random": lambda capacity: RandomSampler(),
}
PRIORITIZED = ("rank_exact", "rank_lagged", REFERENCE)
BASELINE_PACKAGE = "replay_baseline"


def add_baseline(package: Path) -> None:
    """Adds ``before_rank_exact`` and ``before_rank_lagged``: the samplers of an older copy of ``flock_torchrl/replay``
    (at ``package``), imported as ``replay_baseline`` (its ``flock_torchrl.replay`` imports renamed, in a temporary
    copy), so that a change is timed against its predecessor in the same run."""
    global PRIORITIZED
    if not (package / "__init__.py").is_file():
        raise SystemExit(f"--baseline {package}: not a package directory (no __init__.py)")
    root = Path(tempfile.mkdtemp(prefix="bench_replay_"))
    copy = root / BASELINE_PACKAGE
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    for module in copy.glob("*.py"):
        module.write_text(module.read_text().replace("flock_torchrl.replay", BASELINE_PACKAGE))
    sys.path.insert(0, str(root))
    old = importlib.import_module(BASELINE_PACKAGE).RankBasedSampler
    RankBasedSampler.register(old)  # re-ranked and reported like the current sampler
    SAMPLERS["before_rank_exact"] = lambda capacity: old(capacity, alpha=ALPHA, beta=BETA)
    SAMPLERS["before_rank_lagged"] = lambda capacity: old(capacity, alpha=ALPHA, beta=BETA, rerank_every=LAGGED)
    PRIORITIZED = (*PRIORITIZED, "before_rank_exact", "before_rank_lagged")


def joint_transitions(n: int, n_agents: int = 3, seed: int = 0) -> TensorDict:
    """Centralized 3-robot transitions, shaped like FlockingEnv's rollouts."""
    gen = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "agents": {
                "observation": torch.randn(n, n_agents, 18, generator=gen),
                "action": torch.rand(n, n_agents, 2, generator=gen) * 2 - 1,
            },
            "next": {
                "agents": {
                    "observation": torch.randn(n, n_agents, 18, generator=gen),
                    "reward": torch.randn(n, n_agents, 1, generator=gen),
                },
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )


def full_storage(capacity: int, chunk: int = 100_000) -> LazyTensorStorage:
    storage = LazyTensorStorage(capacity)
    for start in range(0, capacity, chunk):
        stop = min(capacity, start + chunk)
        storage.set(torch.arange(start, stop), joint_transitions(stop - start, seed=start))
    return storage


class Case:
    """One sampler kind on the shared full storage: one instance driven directly, one in a buffer.

    Two instances, so that each loop pays its own share of the periodic re-ranks and merges.
    """

    def __init__(self, name: str, capacity: int, storage: LazyTensorStorage, batch: int, seed: int) -> None:
        self.name, self.batch, self.storage = name, batch, storage
        self.prioritized = name in PRIORITIZED
        gen = torch.Generator().manual_seed(seed + 1)
        initial = torch.rand(capacity, generator=gen)
        self.sampler = SAMPLERS[name](capacity)
        self.sampler._rng = torch.Generator().manual_seed(seed)
        self.rb = TensorDictReplayBuffer(
            storage=storage,
            sampler=SAMPLERS[name](capacity),
            priority_key="td_error",
            batch_size=batch,
            generator=torch.Generator().manual_seed(seed),
        )
        for sampler in (self.sampler, self.rb.sampler):  # the buffer's init set default priorities
            self._steady_state(sampler, initial)
        self.td_errors = [torch.rand(batch, 3, generator=gen) for _ in range(16)]
        self.times: dict[str, list[tuple[float, float]]] = {
            key: [] for key in ("sample", "update", "rb_sample", "rb_update")
        }
        self._step = 0

    def _steady_state(self, sampler: Sampler, initial: torch.Tensor) -> None:
        if self.prioritized:
            sampler.update_priority(torch.arange(initial.numel()), initial)
            if isinstance(sampler, RankBasedSampler):
                sampler.rerank()  # start with the priorities ranked, the lag counter at 0

    def _next_error(self) -> torch.Tensor:
        self._step += 1
        return self.td_errors[self._step % len(self.td_errors)]

    def run_sampler_level(self, iters: int, record: bool = True) -> None:
        storage = self.storage
        for _ in range(iters):
            error = self._next_error()
            c0, w0 = time.thread_time(), time.perf_counter()
            index, _ = self.sampler.sample(storage, self.batch)
            c1, w1 = time.thread_time(), time.perf_counter()
            if self.prioritized:
                self.sampler.update_priority(index, error.amax(-1))
            c2, w2 = time.thread_time(), time.perf_counter()
            if record:
                self.times["sample"].append((c1 - c0, w1 - w0))
                self.times["update"].append((c2 - c1, w2 - w1))

    def run_buffer_level(self, iters: int, record: bool = True) -> None:
        for _ in range(iters):
            error = self._next_error()
            c0, w0 = time.thread_time(), time.perf_counter()
            td = self.rb.sample()
            c1, w1 = time.thread_time(), time.perf_counter()
            td.set("td_error", error)
            self.rb.update_tensordict_priority(td)
            c2, w2 = time.thread_time(), time.perf_counter()
            if record:
                self.times["rb_sample"].append((c1 - c0, w1 - w0))
                self.times["rb_update"].append((c2 - c1, w2 - w1))


def summary(samples: list[float]) -> dict[str, float]:
    micro = [s * 1e6 for s in samples]
    return {"mean_us": statistics.fmean(micro), "median_us": statistics.median(micro), "n": len(micro)}


def case_result(case: Case) -> dict:
    result: dict = {"sampler": case.name}
    for clock, column in (("cpu", 0), ("wall", 1)):
        table = {key: [t[column] for t in times] for key, times in case.times.items()}
        table["total"] = [a + b for a, b in zip(table["sample"], table["update"])]
        table["rb_total"] = [a + b for a, b in zip(table["rb_sample"], table["rb_update"])]
        result[clock] = {key: summary(values) for key, values in table.items()}
    if isinstance(case.sampler, RankBasedSampler):
        result["rerank_every"] = case.sampler.rerank_every
        result["merge_threshold"] = case.sampler._merge_threshold
    return result


def add_ratios(rows: list[dict]) -> None:
    reference = next(row for row in rows if row["sampler"] == REFERENCE)
    for row in rows:
        row["ratio_vs_torchrl"] = {
            f"{key}_{stat}": row["cpu"][key][f"{stat}_us"] / reference["cpu"][key][f"{stat}_us"]
            for key in ("sample", "update", "total", "rb_sample", "rb_update", "rb_total")
            for stat in ("mean", "median")
            if reference["cpu"][key][f"{stat}_us"] > 0
        }


def time_rerank(capacity: int, repeats: int) -> dict[str, float]:
    """The cost of one full re-rank of a full buffer (what the lagged mode pays every rerank_every updates)."""
    sampler = RankBasedSampler(capacity, alpha=ALPHA, beta=BETA, rerank_every=LAGGED)
    sampler.update_priority(torch.arange(capacity), torch.rand(capacity))
    times = []
    for _ in range(repeats):
        sampler.update_priority(torch.arange(capacity), torch.rand(capacity))  # pending >= threshold
        c0 = time.thread_time()
        sampler.rerank()
        times.append(time.thread_time() - c0)
    return {"rerank_ms_median": statistics.median(times) * 1e3, "rerank_ms_mean": statistics.fmean(times) * 1e3}


def bench_capacity(capacity: int, args: argparse.Namespace) -> dict:
    storage = full_storage(capacity)
    cases = [Case(name, capacity, storage, args.batch, seed=i) for i, name in enumerate(SAMPLERS)]
    for case in cases:  # warm-up, not recorded
        case.run_sampler_level(args.warmup, record=False)
        case.run_buffer_level(args.warmup, record=False)
    for _ in range(args.blocks):
        for case in cases:
            case.run_sampler_level(args.iters)
        for case in cases:
            case.run_buffer_level(args.iters)
    rows = [case_result(case) for case in cases]
    add_ratios(rows)
    return {"capacity": capacity, "rows": rows, **time_rerank(capacity, args.rerank_repeats)}


def _lag_until(sampler: RankBasedSampler, storage: LazyTensorStorage, batch: int, slot: int, value: float,
               done: Callable[[], bool], gen: torch.Generator) -> int:
    """Sample + update until ``done()`` (``slot`` keeps ``value``): the number of samples drawn before it."""
    samples = 0
    while not done():
        index, _ = sampler.sample(storage, batch)
        samples += 1
        priority = torch.rand(batch, generator=gen)
        priority[index == slot] = value
        sampler.update_priority(index, priority)
    return samples


def lag_bias(capacity: int, rerank_every: int, batch: int, events: int, seed: int = 0) -> dict:
    """How many samples a boosted (or demoted) slot keeps its old rank for, in the training pattern."""
    storage = full_storage(capacity)
    sampler = RankBasedSampler(capacity, alpha=ALPHA, beta=BETA, rerank_every=rerank_every)
    sampler._rng = torch.Generator().manual_seed(seed)
    gen = torch.Generator().manual_seed(seed + 1)
    sampler.update_priority(torch.arange(capacity), torch.rand(capacity, generator=gen))
    lags: dict[str, list[int]] = {"boost": [], "demote": []}
    for event in range(events):
        for _ in range(int(torch.randint(rerank_every, (1,), generator=gen))):  # a random phase
            index, _ = sampler.sample(storage, batch)
            sampler.update_priority(index, torch.rand(batch, generator=gen))
        index, _ = sampler.sample(storage, batch)
        if event % 2 == 0:  # boost one sampled slot above everything
            kind, slot, value = "boost", int(index[0]), 10.0 + event
            done = lambda: int(sampler.ranks()[0]) == slot  # noqa: E731
        else:  # demote the slot ranked first to zero
            kind, slot, value = "demote", int(sampler.ranks()[0]), 0.0
            index[0] = slot
            done = lambda: int(sampler.ranks()[0]) != slot  # noqa: E731
        priority = torch.rand(batch, generator=gen)
        priority[index == slot] = value
        sampler.update_priority(index, priority)
        lags[kind].append(_lag_until(sampler, storage, batch, slot, value, done, gen))
    summary_ = {kind: {"mean": statistics.fmean(v), "median": statistics.median(v), "max": max(v), "n": len(v)}
                for kind, v in lags.items()}
    return {"capacity": capacity, "rerank_every": rerank_every, "batch": batch, **summary_}


def markdown(results: list[dict]) -> str:
    lines = [
        "| capacity | sampler | sample µs mean / median | update µs mean / median | sample+update µs mean / median "
        "| × TorchRL (mean / median) | rb.sample+update µs mean / median | × TorchRL (mean / median) |",
        "|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for result in results:
        for row in result["rows"]:
            cpu, ratio = row["cpu"], row["ratio_vs_torchrl"]

            def pair(key: str) -> str:
                return f"{cpu[key]['mean_us']:.0f} / {cpu[key]['median_us']:.0f}"

            update = pair("update") if row["sampler"] != "random" else "n/a"
            lines.append(
                f"| {result['capacity']:.0e} | {row['sampler']} | {pair('sample')} | {update} | {pair('total')} "
                f"| {ratio['total_mean']:.2f} / {ratio['total_median']:.2f} | {pair('rb_total')} "
                f"| {ratio['rb_total_mean']:.2f} / {ratio['rb_total_median']:.2f} |"
            )
    return "\n".join(lines)


def goals(results: list[dict]) -> dict:
    largest = max(results, key=lambda result: result["capacity"])
    rows = {row["sampler"]: row for row in largest["rows"]}
    return {
        name: {
            "capacity": largest["capacity"],
            "max_ratio_total_mean": limit,
            "ratio_total_mean": rows[name]["ratio_vs_torchrl"]["total_mean"],
            "met": rows[name]["ratio_vs_torchrl"]["total_mean"] <= limit,
        }
        for name, limit in GOALS.items()
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--capacities", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--blocks", type=int, default=20, help="alternation rounds per capacity")
    parser.add_argument("--iters", type=int, default=50, help="loops per sampler per round")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--rerank-repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU (default: the last one)")
    parser.add_argument("--lag-events", type=int, default=200, help="boosts + demotions for lag_bias")
    parser.add_argument("--lag-only", action="store_true", help="measure only the lagged mode's lag")
    parser.add_argument("--quick", action="store_true", help="a tiny run (CI smoke test)")
    parser.add_argument("--baseline", type=Path, default=None,
                        help="an older copy of flock_torchrl/replay, timed in the same run as before_rank_*")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.quick:
        args.capacities, args.blocks, args.iters, args.warmup, args.rerank_repeats = [2048, 16384], 2, 10, 2, 1
        args.lag_events = 6
    args.capacities = [int(c) for c in args.capacities]
    return args


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    if args.baseline is not None:
        add_baseline(args.baseline)
    torch.set_num_threads(args.threads)
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    torch.manual_seed(0)
    load_before = os.getloadavg()
    lag = lag_bias(10_000, LAGGED, args.batch, args.lag_events)
    print(f"lagged mode (rerank_every={LAGGED}, S=1e4, batch {args.batch}): samples under the old rank, "
          f"boosted slot mean {lag['boost']['mean']:.1f} / max {lag['boost']['max']}, "
          f"demoted slot mean {lag['demote']['mean']:.1f} / max {lag['demote']['max']}")
    if args.lag_only:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"lag": lag}, indent=2))
        return {"lag": lag}
    results = [bench_capacity(capacity, args) for capacity in args.capacities]
    report = {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "threads": torch.get_num_threads(),
            "pinned_cpu": cpu,
            "python": sys.version.split()[0],
            "torch": torch.__version__,
            "torchrl": torchrl.__version__,
            "tensordict": tensordict.__version__,
            "numpy": np.__version__,
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
        },
        "settings": {
            "batch": args.batch,
            "baseline": None if args.baseline is None else str(args.baseline),
            "alpha": ALPHA,
            "beta": BETA,
            "blocks": args.blocks,
            "iters": args.iters,
            "loops_per_sampler": args.blocks * args.iters,
            "clock": "cpu",
            "quick": args.quick,
        },
        "results": results,
        "goals": goals(results),
        "lag": lag,
    }
    table = markdown(results)
    print(table)
    for capacity_result in results:
        print(f"re-rank of a full buffer at {capacity_result['capacity']:.0e}: "
              f"{capacity_result['rerank_ms_median']:.1f} ms (median)")
    for name, goal in report["goals"].items():
        print(f"goal {name}: sample+update mean ≤ {goal['max_ratio_total_mean']}x TorchRL at "
              f"{goal['capacity']:.0e}: {goal['ratio_total_mean']:.2f}x -> {'met' if goal['met'] else 'NOT met'}")
    report["table"] = table
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
