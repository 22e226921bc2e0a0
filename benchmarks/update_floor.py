"""Where the floor of an update round is on this CPU: the round's matrix products alone, against the whole round.

For the bare per-agent loop and the batched update (``bench_maddpg_update``'s implementations, per-agent
batches, fused Adam), whole rounds are timed, and in blocks of their own the same rounds run under a dispatch
mode that times every matrix product (``mm``, ``addmm``, ``bmm``, ``baddbmm``) where it is called: same operands,
layouts and cache state. That is the round's arithmetic at the BLAS library's rate for those exact shapes; the
rest of the round is what batching, fusing or compiling could still remove. A large square product gives the
core's practical peak. Process CPU clock with one thread, blocks interleaved in rotating order, medians.

What the table says, per implementation: the round, its products alone, the rest (autograd, elementwise work,
clipping, Adam, the soft update, Python), the products' GFLOP per round and the rate they reach, and the time
the same FLOPs would take at the core's peak. With ``--throughput PATH`` (a ``train_throughput.py`` JSON) it also
prints the training round's phases beside the update's floor and what a given ratio to the bare round needs.

Usage::

    python benchmarks/update_floor.py                      # writes benchmarks/results/update_floor.json
    python benchmarks/update_floor.py --throughput benchmarks/results/train_throughput.json --target 0.6
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_maddpg_update, run as a script
from bench_maddpg_update import BareMADDPG, TorchRLMADDPG, as_plain, make_batches  # noqa: E402

from flock_torchrl.objectives import ForeachSoftUpdate  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "update_floor.json"
PRODUCTS = {torch.ops.aten.mm, torch.ops.aten.addmm, torch.ops.aten.bmm, torch.ops.aten.baddbmm}


def product_flops(func: torch._ops.OpOverload, args: tuple) -> int:
    """2·m·n·k (times the batch for bmm/baddbmm) of a matrix product called as ``func(*args)``."""
    a, b = [arg for arg in args if isinstance(arg, torch.Tensor)][-2:]
    batch = a.shape[0] if a.ndim == 3 else 1
    return 2 * batch * a.shape[-2] * a.shape[-1] * b.shape[-1]


class ProductTimer(TorchDispatchMode):
    """Times, on the process CPU clock, every matrix product dispatched while active (forward, autograd's backward
    and explicit ones) where it runs: same operands, same layouts, same cache state as without the timer."""

    def __init__(self) -> None:
        super().__init__()
        self.seconds, self.flops, self.calls = 0.0, 0, 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204
        kwargs = kwargs or {}
        if func.overloadpacket not in PRODUCTS:
            return func(*args, **kwargs)
        start = time.process_time()
        result = func(*args, **kwargs)
        self.seconds += time.process_time() - start
        self.flops += product_flops(func, args)
        self.calls += 1
        return result


def timed_products(round_fn: Callable[[], None], rounds: int) -> list[ProductTimer]:
    """One :class:`ProductTimer` per call of ``round_fn``."""
    timers = []
    for _ in range(rounds):
        with ProductTimer() as timer:
            round_fn()
        timers.append(timer)
    return timers


def peak_gflops(size: int, repeats: int) -> float:
    """The core's practical fp32 peak: the median rate of a square ``size`` product."""
    a, b, out = torch.randn(size, size), torch.randn(size, size), torch.empty(size, size)
    torch.mm(a, b, out=out)
    times = []
    for _ in range(repeats):
        start = time.process_time()
        torch.mm(a, b, out=out)
        times.append(time.process_time() - start)
    return 2 * size**3 / statistics.median(times) / 1e9


def time_interleaved(functions: dict[str, Callable[[], None]], rounds: int, block: int, warmup: int) -> dict:
    """Median CPU seconds per call of each function, timed in blocks of ``block`` calls in rotating order."""
    for fn in functions.values():
        for _ in range(warmup):
            fn()
    names, times = list(functions), {name: [] for name in functions}
    for index in range(rounds // block):
        for name in names[index % len(names):] + names[: index % len(names)]:
            for _ in range(block):
                start = time.process_time()
                functions[name]()
                times[name].append(time.process_time() - start)
    return {name: statistics.median(values) for name, values in times.items()}


def build(args: argparse.Namespace) -> dict[str, Callable[[], None]]:
    """The whole rounds of the two implementations (update and soft update), on the same per-agent batches."""
    torch.manual_seed(args.seed)
    n, obs_dim, act_dim = args.n_agents, args.obs_dim, 2
    batches = make_batches(n, obs_dim, act_dim, args.batch, 1.0, n)
    plain = [as_plain(b) for b in batches]
    settings = argparse.Namespace(gamma=0.95, tau=0.01, lr=0.01)
    bare = BareMADDPG(n, obs_dim, act_dim, args.width, 1.0, settings, fused_adam=True)
    batched = TorchRLMADDPG(n, obs_dim, act_dim, args.width, 1.0, settings, True, ForeachSoftUpdate, batched=True)
    stacked = torch.stack(batches)  # [N, K], as the trainer's one-call per-agent sample hands them over

    def batched_round() -> None:
        batched.batched.step(stacked)
        batched.updater.step()

    return {"bare": lambda: bare.round(plain, shared=False), "batched": batched_round}


def measure(args: argparse.Namespace) -> dict:
    rounds = build(args)
    medians = time_interleaved(rounds, args.rounds, args.block_size, args.warmup)
    timers = {name: [] for name in rounds}
    for index in range(args.rounds // args.block_size):  # the products, timed in place, in rotating order too
        names = list(rounds)[index % len(rounds):] + list(rounds)[: index % len(rounds)]
        for name in names:
            timers[name] += timed_products(rounds[name], args.block_size)
    peak = peak_gflops(args.peak_size, args.peak_repeats)
    rows = {}
    for name in rounds:
        whole = medians[name]
        alone = statistics.median(t.seconds for t in timers[name])
        flops = timers[name][0].flops
        rows[name] = {
            "round_ms": whole * 1e3, "products_ms": alone * 1e3, "rest_ms": (whole - alone) * 1e3,
            "products": timers[name][0].calls, "gflop": flops / 1e9, "products_gflops": flops / alone / 1e9,
            "at_peak_ms": flops / (peak * 1e9) * 1e3,
        }
    return {"peak_gflops": peak, "rows": rows}


def run_budget(throughput: dict, minutes: float) -> dict:
    """The update round that a whole run in ``minutes`` allows, after the projection's fill, evaluations and
    checkpoints (ours, CPU clock) are taken off."""
    rounds = throughput["schedule"]["update_rounds"]
    projection = throughput["projection"]["ours"]["cpu"]
    outside_rounds = projection["total_min"] - projection["training_min"]
    return {"minutes": minutes, "update_rounds": rounds, "outside_rounds_min": outside_rounds,
            "round_budget_ms": (minutes - outside_rounds) * 60e3 / rounds}


def round_floor(throughput: dict, update: dict, target: float, minutes: float) -> dict:
    """The training round's phases (ours and bare, from a ``train_throughput`` run) and what ``target`` and a run
    of ``minutes`` need."""
    name = list(throughput["stages"])[-1]
    stage = {impl: throughput["stages"][name][impl]["cpu"] for impl in ("ours", "bare")}
    phases = {impl: stage[impl]["phase_ms_per_round"] for impl in ("ours", "bare")}
    bare_round, ours_round = stage["bare"]["ms_per_round"], stage["ours"]["ms_per_round"]
    outside = sum(ms for phase, ms in phases["ours"].items() if phase != "update")
    bare_outside = sum(ms for phase, ms in phases["bare"].items() if phase != "update")
    products = update["rows"]["batched"]["products_ms"]
    return {
        "stage": name, "ours_round_ms": ours_round, "bare_round_ms": bare_round, "phases": phases,
        "target_ratio": target, "target_round_ms": target * bare_round,
        "ours_outside_update_ms": outside, "bare_outside_update_ms": bare_outside,
        "update_budget_ms": target * bare_round - outside,
        "update_budget_with_bare_outside_ms": target * bare_round - bare_outside,
        "update_products_ms": products,
        "best_round_with_products_only_ms": products + outside,
        "best_ratio_with_products_only": (products + outside) / bare_round,
        "update_at_peak_ms": update["rows"]["batched"]["at_peak_ms"],
        "run": run_budget(throughput, minutes),
    }


def print_tables(result: dict) -> None:
    print(f"core peak (fp32 {result['settings']['peak_size']}² product): {result['update']['peak_gflops']:.0f} GFLOPS")
    print("\n| update round | round ms | products ms | rest ms | products | GFLOP | products GFLOPS "
          "| same FLOPs at peak ms |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, row in result["update"]["rows"].items():
        print(f"| {name} | {row['round_ms']:.2f} | {row['products_ms']:.2f} | {row['rest_ms']:.2f} | "
              f"{row['products']} | {row['gflop']:.3f} | {row['products_gflops']:.0f} | {row['at_peak_ms']:.2f} |")
    floor = result.get("round")
    if floor is None:
        return
    print(f"\ntraining round ({floor['stage']} stage): ours {floor['ours_round_ms']:.2f} ms, bare "
          f"{floor['bare_round_ms']:.2f} ms; {floor['target_ratio']}x the bare round is "
          f"{floor['target_round_ms']:.2f} ms")
    print("\n| phase | ours ms | bare ms |\n|---|---:|---:|")
    for phase, ms in floor["phases"]["ours"].items():
        print(f"| {phase} | {ms:.2f} | {floor['phases']['bare'][phase]:.2f} |")
    print(f"\nleft for the update at {floor['target_ratio']}x: {floor['update_budget_ms']:.2f} ms with today's other "
          f"phases, {floor['update_budget_with_bare_outside_ms']:.2f} ms with the bare loop's; the batched update's "
          f"products alone take {floor['update_products_ms']:.2f} ms, so a round with nothing but them and today's "
          f"other phases would be {floor['best_ratio_with_products_only']:.2f}x the bare round")
    run = floor["run"]
    print(f"a {run['minutes']:g}-minute run: {run['update_rounds']:,} rounds after {run['outside_rounds_min']:.2f} min "
          f"of fill, evaluations and checkpoints leave {run['round_budget_ms']:.2f} ms per round; the batched "
          f"update's products at the core's peak take {floor['update_at_peak_ms']:.2f} ms and today's other phases "
          f"{floor['ours_outside_update_ms']:.2f} ms")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line; ``parse_args([])`` gives the default shapes and timing settings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--obs-dim", type=int, default=39, help="3 robots, 5 obstacles (the paper's static scenario)")
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=200, help="timed calls per function")
    parser.add_argument("--block-size", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--peak-size", type=int, default=1536)
    parser.add_argument("--peak-repeats", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--throughput", type=Path, default=None, help="a train_throughput.py JSON to set beside")
    parser.add_argument("--target", type=float, default=0.6, help="the ratio to the bare round to budget for")
    parser.add_argument("--minutes", type=float, default=9.0, help="the whole run's wall time to budget for")
    parser.add_argument("--out", type=Path, default=RESULTS)
    return parser.parse_args(argv)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    result = {"benchmark": "update_floor", "torch": torch.__version__, "machine": platform.processor() or
              platform.machine(), "settings": settings, "update": measure(args)}
    if args.throughput is not None:
        result["round"] = round_floor(json.loads(args.throughput.read_text()), result["update"], args.target,
                                      args.minutes)
    print_tables(result)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
