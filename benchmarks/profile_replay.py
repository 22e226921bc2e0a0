"""Where the exact RankBasedSampler's "sample 1024 + update_priority" loop spends its time (cProfile).

Fills a sampler of the given capacity (random priorities), runs warm-up loops, then profiles ``--loops``
loops and prints the functions with the largest own time (µs per loop: profiling inflates the
absolute numbers, the shares are what it shows). Writes the rows as JSON.

Usage::

    python benchmarks/profile_replay.py                          # capacity 1e6, writes benchmarks/results/replay_profile.json
    python benchmarks/profile_replay.py --capacity 100000 --out /tmp/profile.json
"""
from __future__ import annotations

import argparse
import cProfile
import json
import pstats
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage

from flock_torchrl.replay import RankBasedSampler

RESULTS = Path(__file__).parent / "results" / "replay_profile.json"
BATCH = 1024
WARMUP_LOOPS = 50  # enough for the first merges of the index to have happened


def _filled_sampler(capacity: int) -> tuple[RankBasedSampler, LazyTensorStorage]:
    storage = LazyTensorStorage(capacity)
    storage.set(torch.arange(capacity), TensorDict({"x": torch.zeros(capacity, 1)}, [capacity]))
    sampler = RankBasedSampler(capacity, alpha=0.7, beta=0.5)
    sampler.mark_update(torch.arange(capacity), storage=storage)
    sampler.update_priority(torch.arange(capacity), torch.rand(capacity))
    return sampler, storage


def _loops(sampler: RankBasedSampler, storage: LazyTensorStorage, n: int) -> None:
    for _ in range(n):
        index, _ = sampler.sample(storage, BATCH)
        sampler.update_priority(index, torch.rand(BATCH))


def profile(capacity: int, loops: int, top: int) -> list[dict]:
    """The ``top`` functions by own time: name, calls per loop, own and cumulative µs per loop."""
    sampler, storage = _filled_sampler(capacity)
    _loops(sampler, storage, WARMUP_LOOPS)
    profiler = cProfile.Profile()
    profiler.runcall(_loops, sampler, storage, loops)
    stats = pstats.Stats(profiler).stats
    rows = [
        {
            "function": f"{Path(file).name}:{line}({name})",
            "calls_per_loop": calls / loops,
            "own_us_per_loop": own / loops * 1e6,
            "cumulative_us_per_loop": cumulative / loops * 1e6,
        }
        for (file, line, name), (_, calls, own, cumulative, _) in stats.items()
    ]
    rows.sort(key=lambda row: -row["own_us_per_loop"])
    return rows[:top]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capacity", type=int, default=1_000_000)
    parser.add_argument("--loops", type=int, default=300)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = profile(args.capacity, args.loops, args.top)
    total = sum(row["own_us_per_loop"] for row in rows)
    print(f"capacity {args.capacity}, batch {BATCH}, {args.loops} loops (µs per loop under cProfile)")
    print(f"{'own µs':>8} {'cum µs':>8} {'calls':>6}  function")
    for row in rows:
        print(f"{row['own_us_per_loop']:8.0f} {row['cumulative_us_per_loop']:8.0f} "
              f"{row['calls_per_loop']:6.1f}  {row['function']}")
    print(f"top {args.top} own time: {total:.0f} µs per loop")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"capacity": args.capacity, "batch": BATCH, "loops": args.loops,
                                    "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
