"""Environment throughput: FlockingEnv vs a plain-torch reference of the same step vs VMAS ``flocking``.

Every implementation runs the loop a training collector runs: a fixed random action, one step, and the
reset of the envs whose episode ended (all of them every 60 steps, by truncation). Throughput is
``num_envs × steps / second`` (env-steps/s).

* ``flocking``: :class:`flock_torchrl.envs.FlockingEnv` through TorchRL's public
  ``env.step_and_maybe_reset(td)`` (what ``torchrl.collectors.Collector`` calls): ``EnvBase.step`` with its
  spec checks, ``step_mdp``, and the partial ``reset`` of done envs. The headline number.
* ``flocking_nearest`` (extra): the same with ``obstacle_order="nearest"`` (a sort of each robot's obstacle
  blocks per step): what that option costs.
* ``flocking_nearest_compiled`` (extra): ``obstacle_order="nearest"`` (the training default) with
  ``compile_kernel=True``; its one-off compile is timed apart (``compile_s``, wall clock: inductor compiles in
  worker processes).
* ``flocking_rollout`` (extra): ``env.rollout(steps, policy, break_when_any_done=False)`` with a constant
  policy: the same steps plus stacking the trajectory.
* ``flocking_raw`` (extra, diagnostic): ``env._step(td)`` and ``env._reset(td)`` called directly, bypassing
  ``EnvBase``: the simulator compute plus the output TensorDict construction only.
* ``plain_torch``: :class:`plain_torch_flocking.PlainTorchFlocking`, the same computation (and the same
  ``step_and_maybe_reset`` loop) in plain torch, natural ``[B, N, 2]`` layout: the reference of the goals.
* ``plain_torch_envlast`` (extra): :class:`plain_torch_flocking.PlainTorchFlockingEnvLast`, the same plain
  code with env-last ``[K, 2, B]`` state (FlockingEnv's internal layout): the tuned plain-torch floor.
* ``vmas``: ``vmas.make_env("flocking", n_agents=3, max_steps=60)`` on the CPU, stepped with a fixed random
  action list, ``env.reset()`` when done ("n/a" if vmas is not installed).

Threads are pinned (``torch.set_num_threads``); for each batch size the implementations alternate within
every repeat so machine noise hits all of them alike; medians over repeats are reported. With one thread
the headline clock is the process CPU time (``time.process_time``), which a shared machine's other jobs
do not inflate by descheduling us; wall-clock medians are printed and stored beside it (``--clock wall``
makes wall time the headline; it is the default with several threads).

Usage::

    python benchmarks/bench_env.py                      # full run, writes benchmarks/results/env.json
    python benchmarks/bench_env.py --quick --out /tmp/env.json
    python benchmarks/bench_env.py --threads 2 --sizes 1024
    python benchmarks/bench_env.py --profile            # torch.profiler tables of FlockingEnv at B=1 and 1024
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDict

sys.path.insert(0, str(Path(__file__).resolve().parent))  # plain_torch_flocking, run as a script
from plain_torch_flocking import PlainTorchFlocking, PlainTorchFlockingEnvLast  # noqa: E402

from flock_torchrl.envs import FlockingEnv  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "env.json"
IMPLS = ("flocking", "flocking_compiled", "flocking_nearest", "flocking_nearest_compiled", "flocking_rollout", "flocking_raw", "plain_torch",
         "plain_torch_envlast", "vmas")
# Goals the project reports against (measured, never assumed).
GOALS = {"flocking_at_1024_min": 1_000_000, "vs_vmas_at_1024_min": 25.0, "vs_plain_at_1024_min": 0.5,
         "flocking_at_1_min": 3_000}

Runner = Callable[[int], None]  # runs `steps` env steps (with resets)


def fixed_action(num_envs: int, n_robots: int, max_force: float, device: str, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return ((torch.rand(num_envs, n_robots, 2, generator=gen) * 2 - 1) * max_force).to(device)


# ----------------------------------------------------------------------------- runners
def make_flocking(
    num_envs: int, args: argparse.Namespace, compile_kernel: bool = False, obstacle_order: str = "index"
) -> Runner:
    env = FlockingEnv(num_envs=num_envs, scenario=args.scenario, seed=0, device=args.device,
                      compile_kernel=compile_kernel, obstacle_order=obstacle_order)
    action = fixed_action(num_envs, env.n_robots, env.config.max_force, args.device)
    state = {"td": env.reset()}

    def run(steps: int) -> None:
        td = state["td"]
        for _ in range(steps):
            td.set(("agents", "action"), action)
            _, td = env.step_and_maybe_reset(td)
        state["td"] = td

    return run


def make_flocking_rollout(num_envs: int, args: argparse.Namespace) -> Runner:
    env = FlockingEnv(num_envs=num_envs, scenario=args.scenario, seed=0, device=args.device)
    action = fixed_action(num_envs, env.n_robots, env.config.max_force, args.device)

    def policy(td):
        return td.set(("agents", "action"), action)

    def run(steps: int) -> None:
        env.rollout(steps, policy, break_when_any_done=False)

    return run


def make_flocking_raw(num_envs: int, args: argparse.Namespace) -> Runner:
    env = FlockingEnv(num_envs=num_envs, scenario=args.scenario, seed=0, device=args.device)
    action = fixed_action(num_envs, env.n_robots, env.config.max_force, args.device)
    env.reset()

    def run(steps: int) -> None:
        for _ in range(steps):
            td = env._step(_action_td(env, action))
            done = td.get("done")
            if done.any():
                env._reset(_reset_td(env, done))

    return run


def _action_td(env: FlockingEnv, action: torch.Tensor) -> TensorDict:
    return TensorDict({"agents": TensorDict({"action": action}, batch_size=action.shape[:2])},
                      batch_size=action.shape[:1], device=env.device)


def _reset_td(env: FlockingEnv, done: torch.Tensor) -> TensorDict:
    return TensorDict({"_reset": done}, batch_size=done.shape[:1], device=env.device)


def make_plain(num_envs: int, args: argparse.Namespace, layout: type = PlainTorchFlocking) -> Runner:
    probe = FlockingEnv(num_envs=1, scenario=args.scenario, seed=0)  # the same config, for the same constants
    sim = layout(num_envs, probe.config, seed=0, device=args.device)
    action = fixed_action(num_envs, sim.n, probe.config.max_force, args.device)
    sim.reset()

    def run(steps: int) -> None:
        for _ in range(steps):
            sim.step_and_maybe_reset(action)

    return run


def vmas_available() -> bool:
    return importlib.util.find_spec("vmas") is not None


def make_vmas(num_envs: int, args: argparse.Namespace) -> Runner:
    import vmas

    env = vmas.make_env("flocking", num_envs=num_envs, device=args.device, continuous_actions=True,
                        n_agents=3, n_obstacles=5, max_steps=60, seed=0)
    actions = env.get_random_actions()  # fixed random forces, one [B, 2] tensor per agent
    env.reset()

    def run(steps: int) -> None:
        for _ in range(steps):
            _, _, dones, _ = env.step(actions)
            if dones.all():
                env.reset()
            elif dones.any():
                for index in dones.nonzero().flatten().tolist():
                    env.reset_at(index)

    return run


FACTORIES: dict[str, Callable[[int, argparse.Namespace], Runner]] = {
    "flocking": make_flocking,
    "flocking_compiled": lambda num_envs, args: make_flocking(num_envs, args, compile_kernel=True),
    "flocking_nearest": lambda num_envs, args: make_flocking(num_envs, args, obstacle_order="nearest"),
    "flocking_nearest_compiled": lambda num_envs, args: make_flocking(num_envs, args, compile_kernel=True,
                                                                      obstacle_order="nearest"),
    "flocking_rollout": make_flocking_rollout,
    "flocking_raw": make_flocking_raw,
    "plain_torch": make_plain,
    "plain_torch_envlast": lambda num_envs, args: make_plain(num_envs, args, PlainTorchFlockingEnvLast),
    "vmas": make_vmas,
}


# ----------------------------------------------------------------------------- timing
def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def measure(num_envs: int, impls: list[str], args: argparse.Namespace) -> dict[str, dict[str, list[float]]]:
    """Env-steps/s of every implementation by CPU time and by wall time, repeats interleaved."""
    runners = {name: FACTORIES[name](num_envs, args) for name in impls}
    steps = {name: (args.vmas_steps if name == "vmas" else args.steps) for name in impls}
    samples: dict[str, dict[str, list[float]]] = {"cpu": {n: [] for n in impls}, "wall": {n: [] for n in impls},
                                                  "warmup_wall_s": {}}
    for name, run in runners.items():  # warm-up: one episode and a reset (and the compile of a compiled kernel)
        wall = time.perf_counter()
        run(args.warmup)
        samples["warmup_wall_s"][name] = time.perf_counter() - wall
    for _ in range(args.repeats):
        for name, run in runners.items():
            sync(args.device)
            wall, cpu = time.perf_counter(), time.process_time()
            run(steps[name])
            sync(args.device)
            cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
            samples["cpu"][name].append(num_envs * steps[name] / cpu)
            samples["wall"][name].append(num_envs * steps[name] / wall)
    return samples


def ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a / b


def summarize(num_envs: int, samples: dict[str, dict[str, list[float]]], clock: str) -> dict:
    """One table row: medians on the headline ``clock`` (ratios too), and the other clock's medians."""
    med = {name: (statistics.median(samples[clock][name]) if name in samples[clock] else None) for name in IMPLS}
    other = "wall" if clock == "cpu" else "cpu"
    row: dict = {"num_envs": num_envs, "clock": clock}
    row.update({f"{name}_steps_per_s": med[name] for name in IMPLS})
    row["ratio_flocking_plain"] = ratio(med["flocking"], med["plain_torch"])
    row["ratio_flocking_vmas"] = ratio(med["flocking"], med["vmas"])
    row["ratio_flocking_compiled_plain"] = ratio(med["flocking_compiled"], med["plain_torch"])
    row["ratio_flocking_compiled_vmas"] = ratio(med["flocking_compiled"], med["vmas"])
    row["ratio_flocking_plain_envlast"] = ratio(med["flocking"], med["plain_torch_envlast"])
    row["ratio_flocking_nearest_flocking"] = ratio(med["flocking_nearest"], med["flocking"])
    row["ratio_flocking_nearest_compiled_nearest"] = ratio(med["flocking_nearest_compiled"], med["flocking_nearest"])
    row["ratio_flocking_raw_plain"] = ratio(med["flocking_raw"], med["plain_torch"])
    row["ratio_flocking_raw_plain_envlast"] = ratio(med["flocking_raw"], med["plain_torch_envlast"])
    row[f"{other}_clock_steps_per_s"] = {
        name: (statistics.median(samples[other][name]) if name in samples[other] else None) for name in IMPLS
    }
    row["warmup_wall_s"] = samples["warmup_wall_s"]  # includes the one-off compile of compiled kernels
    row["samples"] = samples
    return row


def evaluate_goals(rows: list[dict]) -> dict:
    by_b = {row["num_envs"]: row for row in rows}
    goals: dict = {}
    if 1024 in by_b:
        r = by_b[1024]
        goals["flocking_at_1024"] = _goal(r["flocking_steps_per_s"], GOALS["flocking_at_1024_min"])
        goals["vs_vmas_at_1024"] = _goal(r["ratio_flocking_vmas"], GOALS["vs_vmas_at_1024_min"])
        goals["vs_plain_at_1024"] = _goal(r["ratio_flocking_plain"], GOALS["vs_plain_at_1024_min"])
        goals["vs_plain_envlast_at_1024"] = _goal(r["ratio_flocking_plain_envlast"], GOALS["vs_plain_at_1024_min"])
        goals["compiled_at_1024"] = _goal(r["flocking_compiled_steps_per_s"], GOALS["flocking_at_1024_min"])
        goals["vs_vmas_compiled_at_1024"] = _goal(r["ratio_flocking_compiled_vmas"], GOALS["vs_vmas_at_1024_min"])
    if 1 in by_b:
        goals["flocking_at_1"] = _goal(by_b[1]["flocking_steps_per_s"], GOALS["flocking_at_1_min"])
        goals["compiled_at_1"] = _goal(by_b[1]["flocking_compiled_steps_per_s"], GOALS["flocking_at_1_min"])
    return goals


def _goal(value: float | None, minimum: float) -> dict:
    return {"value": value, "min": minimum, "met": None if value is None else bool(value >= minimum)}


def machine_info(args: argparse.Namespace) -> dict:
    import tensordict
    import torchrl

    info = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "tensordict": tensordict.__version__,
        "vmas": None,
        "threads": torch.get_num_threads(),
        "device": args.device,
    }
    if vmas_available():
        import vmas

        info["vmas"] = getattr(vmas, "__version__", "unknown")
    if args.device.startswith("cuda"):
        info["gpu"] = torch.cuda.get_device_name(args.device)
    return info


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


# ----------------------------------------------------------------------------- output
def _fmt(value: float | None, ratio_: bool = False) -> str:
    if value is None:
        return "n/a"
    return f"{value:.2f}×" if ratio_ else f"{value:,.0f}"


def markdown(rows: list[dict], threads: int, clock: str) -> str:
    lines = [
        f"Env-steps/s, median, {clock} clock ({threads} thread(s)); FlockingEnv via env.step_and_maybe_reset",
        "",
        "| B | FlockingEnv | plain torch | VMAS | Flocking/plain | Flocking/VMAS | plain env-last "
        "| Flocking/plain env-last |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['num_envs']} | {_fmt(r['flocking_steps_per_s'])} | {_fmt(r['plain_torch_steps_per_s'])} | "
            f"{_fmt(r['vmas_steps_per_s'])} | {_fmt(r['ratio_flocking_plain'], True)} | "
            f"{_fmt(r['ratio_flocking_vmas'], True)} | {_fmt(r['plain_torch_envlast_steps_per_s'])} | "
            f"{_fmt(r['ratio_flocking_plain_envlast'], True)} |"
        )
    lines += [
        "",
        "Extra FlockingEnv paths (env-steps/s, median)",
        "",
        "| B | step_and_maybe_reset | compile_kernel=True | compiled/VMAS | rollout | raw _step/_reset (no EnvBase) "
        "| raw/plain | raw/plain env-last | obstacle_order=nearest | nearest/index |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['num_envs']} | {_fmt(r['flocking_steps_per_s'])} | {_fmt(r['flocking_compiled_steps_per_s'])} | "
            f"{_fmt(r['ratio_flocking_compiled_vmas'], True)} | {_fmt(r['flocking_rollout_steps_per_s'])} | "
            f"{_fmt(r['flocking_raw_steps_per_s'])} | {_fmt(r['ratio_flocking_raw_plain'], True)} | "
            f"{_fmt(r['ratio_flocking_raw_plain_envlast'], True)} | {_fmt(r['flocking_nearest_steps_per_s'])} | "
            f"{_fmt(r['ratio_flocking_nearest_flocking'], True)} |"
        )
    other = "wall" if clock == "cpu" else "cpu"
    lines += ["", f"The same on the {other} clock (env-steps/s, median)", "",
              "| B | FlockingEnv | plain torch | plain env-last | VMAS | Flocking/plain | Flocking/VMAS |",
              "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        o = r[f"{other}_clock_steps_per_s"]
        lines.append(
            f"| {r['num_envs']} | {_fmt(o['flocking'])} | {_fmt(o['plain_torch'])} | "
            f"{_fmt(o['plain_torch_envlast'])} | "
            f"{_fmt(o['vmas'])} | {_fmt(ratio(o['flocking'], o['plain_torch']), True)} | "
            f"{_fmt(ratio(o['flocking'], o['vmas']), True)} |"
        )
    return "\n".join(lines)


def goals_markdown(goals: dict) -> str:
    lines = ["", "| goal | measured | target | met |", "|---|---:|---:|:---:|"]
    for name, g in goals.items():
        is_ratio = name.startswith("vs_")
        lines.append(f"| {name} | {_fmt(g['value'], is_ratio)} | {_fmt(g['min'], is_ratio)} | "
                     f"{'n/a' if g['met'] is None else ('yes' if g['met'] else 'NO')} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- profiling
def profile(args: argparse.Namespace, sizes: tuple[int, ...] = (1, 1024), steps: int = 120) -> None:
    """Prints torch.profiler's self-CPU-time table of the ``step_and_maybe_reset`` loop."""
    from torch.profiler import ProfilerActivity, profile as torch_profile

    for num_envs in sizes:
        run = make_flocking(num_envs, args)
        run(args.warmup)
        with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
            run(steps)
        print(f"\n## FlockingEnv.step_and_maybe_reset, B={num_envs}, {steps} steps")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))


# ----------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--steps", type=int, default=240, help="steps per repeat (240 = 4 episodes)")
    parser.add_argument("--vmas-steps", type=int, default=120, help="steps per repeat for VMAS (slow)")
    parser.add_argument("--warmup", type=int, default=61, help="untimed steps first (one episode + a reset)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--scenario", default="static")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--impls", nargs="+", default=list(IMPLS), choices=IMPLS)
    parser.add_argument("--no-vmas", action="store_true")
    parser.add_argument("--quick", action="store_true", help="tiny sizes and steps (the smoke test)")
    parser.add_argument("--profile", action="store_true", help="print torch.profiler tables instead")
    parser.add_argument("--clock", choices=("cpu", "wall"), default=None,
                        help="headline clock: process CPU time (robust on a shared machine; the default with one "
                             "thread) or wall time (the default with several threads, whose CPU time adds up)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.steps, args.vmas_steps, args.warmup, args.repeats = [1, 16], 61, 61, 2, 2
    if args.clock is None:
        args.clock = "cpu" if args.threads == 1 else "wall"
    for name in ("steps", "vmas_steps", "repeats", "threads"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    return args


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.profile:
        profile(args)
        return {}
    impls = [name for name in args.impls if not (name == "vmas" and (args.no_vmas or not vmas_available()))]
    rows = []
    for num_envs in args.sizes:
        rows.append(summarize(num_envs, measure(num_envs, impls, args), args.clock))
        print(f"B={num_envs} done", file=sys.stderr, flush=True)
    goals = evaluate_goals(rows)
    result = {
        "benchmark": "env",
        "machine": machine_info(args),
        "settings": {
            "scenario": args.scenario, "n_robots": 3, "n_obstacles": 5, "sizes": args.sizes, "steps": args.steps,
            "vmas_steps": args.vmas_steps, "warmup": args.warmup, "repeats": args.repeats,
            "flocking_loop": "env.step_and_maybe_reset(td) with a fixed random action",
            "statistic": "median over repeats of num_envs * steps / seconds",
            "clock": args.clock,
            "clock_note": "cpu = time.process_time() of this single-threaded process (immune to being descheduled "
                          "on a shared machine); the other clock's medians are in each row too",
        },
        "results": rows,
        "goals": goals,
    }
    print(markdown(rows, args.threads, args.clock))
    print(goals_markdown(goals))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwrote {args.out}", file=sys.stderr)
    return result


if __name__ == "__main__":
    main()
