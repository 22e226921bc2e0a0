"""Training throughput: ``MADDPGTrainer`` on the paper config vs the same loop in bare torch, and a projection
of the wall time of the full 60,000-episode paper run.

What runs:

* ``ours``: :class:`flock_torchrl.trainers.maddpg_trainer.MADDPGTrainer` built from the composed Hydra config
  (``experiment=paper`` with ``logger=none train.progress=false`` and the extra overrides given), driven by the
  loop of ``MADDPGTrainer.train`` without its evaluations and checkpoints: ``collect_step()`` then
  ``update_round()`` while ``updates_due()``.
* ``bare``: :class:`bare_torch_maddpg.BareMADDPGTrainer`, the same work (same sizes, schedule, sampler law,
  Algorithm 1 order) in plain torch, filled from the same config.

Stages: each has its own ``ours`` + ``bare`` pair, filled to ``learning_starts`` by collection (timed: the
fill rate). Stage ``early`` starts timing there (buffer just past ``learning_starts``); stage ``full`` first
fast-forwards its pair to the buffer's capacity with collection only (the rounds this leaves due are skipped):
a 1e6-transition buffer is where the paper run spends most of its rounds. After an untimed warm-up, every
(stage, implementation) runs ``--repeats`` timed blocks of ``--episodes`` episodes, all interleaved (the order
reverses every repeat) so that drifting load on a shared machine hits all of them alike. One evaluation (with
and without the trajectory figure) and checkpoint saves at each stage's buffer size are timed apart.

Each block records process CPU time (``time.process_time``: with one thread a fair measure on a shared
machine) and wall time, and per-phase times from a timer with both clocks that replaces the trainer's
``PhaseTimer`` (the same phases on both sides: env, replay_write, replay_sample, update, replay_priority;
``other`` is the rest of the loop). Medians over repeats.

Projection of the paper run, per implementation and clock::

    fill (learning_starts / fill rate)
    + Σ rounds × per-round time (all-inclusive: the round and the collection of update_every transitions),
      per-round time linear in the buffer size S between the two stages (constant if only one stage ran)
    + the run's evaluations (and figures) × measured eval time
    + the run's checkpoints × save time, linear in S through the measured points (through 0 with one point)

Usage::

    python benchmarks/train_throughput.py          # full run, writes benchmarks/results/train_throughput.json
    python benchmarks/train_throughput.py --quick --out /tmp/t.json   # experiment=smoke, seconds
    python benchmarks/train_throughput.py env=free algorithm=maddpg --episodes 500 --stages early
    python benchmarks/train_throughput.py --profile 20          # also torch.profiler tables of 20 env steps each
    python benchmarks/train_throughput.py algorithm.update_mode=sequential --stages early   # the per-agent loop
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import torch
from omegaconf import DictConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bare_torch_maddpg, run as a script
from bare_torch_maddpg import BareConfig, BareMADDPGTrainer  # noqa: E402

from flock_torchrl.hydra_app import compose  # noqa: E402
from flock_torchrl.build import flocking_config, total_update_rounds  # noqa: E402
from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer  # noqa: E402
from flock_torchrl.trainers.timing import PhaseTimer  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "train_throughput.json"
IMPLS = ("ours", "bare")
PHASES = ("env", "replay_write", "replay_sample", "update", "replay_priority", "other")
BASE_OVERRIDES = ("logger=none", "train.progress=false")
QUICK_OVERRIDES = ("experiment=smoke",)
GOALS = {"projected_minutes_max": 15.0, "ratio_ours_bare_max": 1.3, "ratio_round_max": 0.6}


class DualClockTimer(PhaseTimer):
    """A :class:`PhaseTimer` that accumulates process CPU seconds (``cpu_totals``) beside wall seconds."""

    def __init__(self, synchronize: bool = False) -> None:
        super().__init__(synchronize=synchronize)
        self.cpu_totals: dict[str, float] = defaultdict(float)

    @contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            if self.synchronize:
                torch.cuda.synchronize()
            self.totals[phase] += time.perf_counter() - wall
            self.cpu_totals[phase] += time.process_time() - cpu


# ----------------------------------------------------------------------------- building
def bare_config(cfg: DictConfig) -> BareConfig:
    """The bare reference's settings, read from the same composed config as the trainer."""
    alg, replay, noise = cfg.algorithm, cfg.replay, cfg.algorithm.noise
    sampler = replay.sampler
    models = (cfg.model.actor, cfg.model.critic)
    if alg.parameter_sharing or any((m.depth, m.num_cells, m.activation) != (2, models[0].num_cells, "relu")
                                    for m in models):
        raise ValueError(f"the bare reference implements separate per-agent 2-hidden-layer ReLU networks of one "
                         f"width only, got model={dict(cfg.model)} parameter_sharing={alg.parameter_sharing}")
    if alg.actor_lr != alg.critic_lr:
        raise ValueError(f"the bare reference uses one learning rate, got actor_lr={alg.actor_lr} "
                         f"critic_lr={alg.critic_lr}")
    if replay.prioritized and replay.name != "rank":
        raise ValueError(f"the bare reference has a rank-based or a uniform sampler, not replay={replay.name!r}")
    return BareConfig(
        num_envs=cfg.env.num_envs, eval_episodes=cfg.train.eval_episodes, eval_seed=cfg.eval.seed, seed=cfg.seed,
        capacity=replay.capacity, batch_size=alg.batch_size, learning_starts=alg.learning_starts,
        update_every=alg.update_every, total_rounds=total_update_rounds(cfg), gamma=alg.gamma, tau=alg.tau,
        lr=alg.critic_lr, max_grad_norm=alg.max_grad_norm, actor_regularization=alg.actor_regularization,
        hidden=cfg.model.actor.num_cells, prioritized=replay.prioritized, sample_per_agent=alg.sample_per_agent,
        alpha=sampler.get("alpha", 0.0), beta=sampler.get("beta", 1.0), beta_final=replay.beta_final or 1.0,
        eps=sampler.get("eps", 1e-6), rerank_every=sampler.get("rerank_every", 100),
        sigma_init=noise.sigma_init, sigma_end=noise.sigma_end,
        anneal_transitions=max(1, int(noise.anneal_fraction * cfg.train.episodes * cfg.env.max_steps)),
        device=cfg.device,
    )


def build(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    torch.manual_seed(cfg.seed)
    ours = MADDPGTrainer(cfg, run_dir / "ours")
    bare = BareMADDPGTrainer(bare_config(cfg), flocking_config(cfg.env), run_dir / "bare")
    return {"ours": ours, "bare": bare}


# ----------------------------------------------------------------------------- measuring
def note(message: str) -> None:
    """Progress on stderr (stdout holds the tables)."""
    print(f"[train_throughput {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def fill(trainer: Any, until: int, synchronize: bool, skip_due_every: int | None = None) -> dict[str, float]:
    """Collection only, until ``until`` transitions are stored.

    With ``skip_due_every`` (a fast-forward, not part of the run's schedule) it goes on to the end of the current
    episodes, so that the timed blocks that follow span the same env steps, and drops the rounds left due
    (one per ``skip_due_every`` transitions), keeping the schedule's phase.
    """
    trainer.timer = DualClockTimer(synchronize)
    start, (wall, cpu) = trainer.counters.transitions, clocks()
    while len(trainer.buffer) < until:
        finished = trainer.collect_step()
    while skip_due_every and not finished:
        finished = trainer.collect_step()
    end_wall, end_cpu = clocks()
    while skip_due_every and trainer.counters.updates_due_at <= trainer.counters.transitions:
        trainer.counters.updates_due_at += skip_due_every
    count = trainer.counters.transitions - start
    return {"transitions": count, "wall_s": end_wall - wall, "cpu_s": end_cpu - cpu,
            "transitions_per_s": {"wall": count / (end_wall - wall), "cpu": count / max(end_cpu - cpu, 1e-9)}}


def run_block(trainer: Any, episodes: int, synchronize: bool) -> dict[str, Any]:
    """``episodes`` episodes of the training loop (collection + due update rounds), with both clocks."""
    trainer.timer = timer = DualClockTimer(synchronize)
    c = trainer.counters
    start = {"transitions": c.transitions, "rounds": c.update_rounds, "episodes": c.episodes}
    size_start, (wall, cpu) = len(trainer.buffer), clocks()
    target = c.episodes + episodes
    while trainer.counters.episodes < target:
        trainer.collect_step()
        while trainer.updates_due():
            trainer.update_round()
    end_wall, end_cpu = clocks()
    c = trainer.counters
    block = {"wall_s": end_wall - wall, "cpu_s": end_cpu - cpu, "transitions": c.transitions - start["transitions"],
             "rounds": c.update_rounds - start["rounds"], "episodes": c.episodes - start["episodes"],
             "buffer_size": (size_start + len(trainer.buffer)) / 2}
    for clock, totals, total in (("wall", timer.totals, block["wall_s"]), ("cpu", timer.cpu_totals, block["cpu_s"])):
        phases = {phase: totals.get(phase, 0.0) for phase in PHASES[:-1]}
        phases["other"] = max(total - sum(phases.values()), 0.0)
        block[f"phases_{clock}_s"] = phases
    return block


def summarize(blocks: list[dict[str, Any]]) -> dict[str, Any]:
    rounds = blocks[0]["rounds"]
    if rounds < 1 or any(b["rounds"] != rounds for b in blocks):
        raise RuntimeError(f"blocks ran different or no update rounds: {[b['rounds'] for b in blocks]}")
    out: dict[str, Any] = {"rounds_per_block": rounds, "transitions_per_block": blocks[0]["transitions"],
                           "buffer_size": statistics.mean(b["buffer_size"] for b in blocks)}
    for clock in ("cpu", "wall"):
        seconds = statistics.median(b[f"{clock}_s"] for b in blocks)
        phases = {p: statistics.median(b[f"phases_{clock}_s"][p] for b in blocks) for p in PHASES}
        phase_sum = sum(phases.values()) or 1.0
        out[clock] = {
            "seconds": seconds, "ms_per_round": 1e3 * seconds / rounds,
            "transitions_per_s": blocks[0]["transitions"] / seconds, "rounds_per_s": rounds / seconds,
            "phase_ms_per_round": {p: 1e3 * s / rounds for p, s in phases.items()},
            "phase_shares": {p: s / phase_sum for p, s in phases.items()},
        }
    return out


def run_stages(pairs: dict[str, dict[str, Any]], args: argparse.Namespace) -> dict[str, Any]:
    """Repeats of one block per stage and implementation, all interleaved (the order reverses every repeat).

    Each stage has its own pair of trainers, so that drifting load on a shared machine hits every stage and
    both implementations alike; medians and ratios per stage.
    """
    combos = [(stage, impl) for stage in pairs for impl in IMPLS]
    samples: dict[str, dict[str, list]] = {stage: {impl: [] for impl in IMPLS} for stage in pairs}
    for repeat in range(args.repeats):
        for stage, impl in (combos if repeat % 2 == 0 else combos[::-1]):
            block = run_block(pairs[stage][impl], args.episodes, args.synchronize)
            samples[stage][impl].append(block)
            note(f"{stage}/{impl} block {repeat + 1}/{args.repeats}: {block['rounds']} rounds, "
                 f"{1e3 * block['cpu_s'] / max(block['rounds'], 1):.2f} ms/round cpu, "
                 f"{1e3 * block['wall_s'] / max(block['rounds'], 1):.2f} wall, buffer {block['buffer_size']:,.0f}")
    stages = {}
    for stage, by_impl in samples.items():
        summary: dict[str, Any] = {impl: summarize(blocks) for impl, blocks in by_impl.items()}
        summary["ratio"] = {clock: {"ms_per_round": _ratio(summary, clock, "ms_per_round"),
                                    "phases": {p: _ratio(summary, clock, "phase_ms_per_round", p) for p in PHASES}}
                            for clock in ("cpu", "wall")}
        summary["samples"] = by_impl
        stages[stage] = summary
    return stages


def _ratio(stage: dict, clock: str, key: str, phase: str | None = None) -> float | None:
    ours, bare = stage["ours"][clock][key], stage["bare"][clock][key]
    if phase is not None:
        ours, bare = ours[phase], bare[phase]
    return ours / bare if bare > 0 else None


def timed(fn, *fn_args) -> dict[str, float]:
    wall, cpu = clocks()
    fn(*fn_args)
    end_wall, end_cpu = clocks()
    return {"wall": end_wall - wall, "cpu": end_cpu - cpu}


def median_times(samples: list[dict[str, float]]) -> dict[str, float]:
    return {clock: statistics.median(s[clock] for s in samples) for clock in ("wall", "cpu")}


def measure_evaluation(trainer: Any, repeats: int) -> dict[str, Any]:
    plain = [timed(trainer.evaluate, False) for _ in range(repeats)]
    figures = [timed(trainer.evaluate, True) for _ in range(2)]  # the first one imports matplotlib
    return {"plain_s": median_times(plain), "figure_cold_s": figures[0], "figure_s": figures[1]}


def measure_checkpoint(trainer: Any, repeats: int) -> dict[str, Any]:
    samples = [timed(trainer.save) for _ in range(repeats)]
    last = trainer.run_dir / "checkpoints" / "last.pt"
    return {"buffer_size": len(trainer.buffer), "file_mb": last.stat().st_size / 1e6, "seconds": median_times(samples)}


# ----------------------------------------------------------------------------- projection
def schedule(cfg: DictConfig) -> dict[str, Any]:
    """The paper run's evaluations, figures and checkpoints, as ``MADDPGTrainer.train`` schedules them."""
    t, per_step = cfg.train, cfg.env.num_envs
    evals = figures = 0
    checkpoint_sizes = []
    episodes = 0
    while episodes < t.episodes:
        episodes += per_step
        last = episodes >= t.episodes
        if _crossed(episodes, per_step, t.eval_every) or last:
            evals += 1
            figures += int(_crossed(episodes, per_step, t.figure_every) or last)
        if _crossed(episodes, per_step, t.checkpoint_every) or last:
            checkpoint_sizes.append(min(episodes * cfg.env.max_steps, cfg.replay.capacity))
    transitions = t.episodes * cfg.env.max_steps
    return {"episodes": t.episodes, "transitions": transitions, "learning_starts": cfg.algorithm.learning_starts,
            "capacity": cfg.replay.capacity, "update_every": cfg.algorithm.update_every,
            "update_rounds": total_update_rounds(cfg), "evaluations": evals, "figures": figures,
            "checkpoints": len(checkpoint_sizes), "checkpoint_buffer_sizes": checkpoint_sizes,
            "save_buffer": bool(t.save_buffer)}


def _crossed(count: int, increment: int, every: int) -> bool:
    return count // every > (count - increment) // every


def _line(points: list[tuple[float, float]], through_zero: bool) -> tuple[float, float]:
    """``(intercept, slope)`` of the least-squares line through ``points`` (through 0 with one point)."""
    xs = sorted({x for x, _ in points})
    if len(xs) < 2:
        x, y = points[0]
        return (0.0, y / x) if through_zero and x > 0 else (y, 0.0)
    mx, my = statistics.mean(x for x, _ in points), statistics.mean(y for _, y in points)
    slope = sum((x - mx) * (y - my) for x, y in points) / sum((x - mx) ** 2 for x, _ in points)
    return my - slope * mx, slope


def project(impl: str, clock: str, sched: dict, fills: dict, stages: dict, evaluation: dict,
            checkpoints: list[dict]) -> dict[str, float]:
    """Minutes of the paper run for one implementation and clock (see the module docstring)."""
    fill_s = sched["learning_starts"] / fills[impl]["transitions_per_s"][clock]
    a, b = _line([(s[impl]["buffer_size"], s[impl][clock]["ms_per_round"] / 1e3) for s in stages.values()], False)
    cost = lambda size: max(a + b * size, 0.0)  # noqa: E731
    grow_end = min(sched["capacity"], sched["transitions"])
    grow_rounds = min(max(grow_end - sched["learning_starts"], 0) // sched["update_every"], sched["update_rounds"])
    full_rounds = sched["update_rounds"] - grow_rounds
    rounds_s = grow_rounds * cost((sched["learning_starts"] + grow_end) / 2) + full_rounds * cost(sched["capacity"])
    ev = evaluation[impl]
    eval_s = ((sched["evaluations"] - sched["figures"]) * ev["plain_s"][clock]
              + max(sched["figures"] - 1, 0) * ev["figure_s"][clock]
              + min(sched["figures"], 1) * ev["figure_cold_s"][clock])  # the first figure imports matplotlib
    c0, c1 = _line([(c[impl]["buffer_size"], c[impl]["seconds"][clock]) for c in checkpoints], True)
    save_s = sum(max(c0 + c1 * size, 0.0) for size in sched["checkpoint_buffer_sizes"])
    total = fill_s + rounds_s + eval_s + save_s
    return {"fill_min": fill_s / 60, "training_min": rounds_s / 60, "evaluation_min": eval_s / 60,
            "checkpoint_min": save_s / 60, "total_min": total / 60,
            "checkpoint_s_at_capacity": max(c0 + c1 * sched["capacity"], 0.0)}


# ----------------------------------------------------------------------------- profile
def profile(trainers: dict[str, Any], env_steps: int, rows: int = 20) -> dict[str, list]:
    from torch.profiler import ProfilerActivity, profile as torch_profile

    tables = {}
    for impl, trainer in trainers.items():
        with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(env_steps):
                trainer.collect_step()
                while trainer.updates_due():
                    trainer.update_round()
        averages = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)[:rows]
        total = sum(e.self_cpu_time_total for e in prof.key_averages()) or 1.0
        tables[impl] = [{"op": e.key, "calls": e.count, "self_cpu_ms_per_step": e.self_cpu_time_total / 1e3 / env_steps,
                         "share": e.self_cpu_time_total / total} for e in averages]
    return tables


# ----------------------------------------------------------------------------- output
def machine_info(threads: int, device: str) -> dict[str, Any]:
    import tensordict
    import torchrl

    processor = platform.processor()
    try:
        processor = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                         if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"python": platform.python_version(), "platform": platform.platform(), "processor": processor,
            "cpu_count": os.cpu_count(), "torch": torch.__version__, "torchrl": torchrl.__version__,
            "tensordict": tensordict.__version__, "threads": threads, "device": device}


def _f(value: float | None, digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:,.{digits}f}"


def markdown(result: dict[str, Any]) -> str:
    head = clock = result["settings"]["headline_clock"]
    lines = []
    for name, stage in result["stages"].items():
        o, b = stage["ours"], stage["bare"]
        lines += [f"### Stage `{name}`: buffer ≈ {o['buffer_size']:,.0f} transitions, "
                  f"{o['rounds_per_block']} rounds per block, medians of {result['settings']['repeats']} "
                  f"(headline clock: {head})", "",
                  "| metric | ours | bare torch | ours / bare |", "|---|---:|---:|---:|"]
        for key, label, digits in (("transitions_per_s", "transitions/s", 0), ("rounds_per_s", "update rounds/s", 1),
                                   ("ms_per_round", "ms per round (all-inclusive)", 2)):
            lines.append(f"| {label} | {_f(o[clock][key], digits)} | {_f(b[clock][key], digits)} | "
                         f"{_f(o[clock][key] / b[clock][key])} |")
        other = "wall" if clock == "cpu" else "cpu"
        lines.append(f"| ms per round ({other} clock) | {_f(o[other]['ms_per_round'])} | "
                     f"{_f(b[other]['ms_per_round'])} | {_f(stage['ratio'][other]['ms_per_round'])} |")
        for phase in PHASES:
            om, bm = o[clock]["phase_ms_per_round"][phase], b[clock]["phase_ms_per_round"][phase]
            lines.append(f"| {phase}: ms/round (share) | {om:.2f} ({100 * o[clock]['phase_shares'][phase]:.0f}%) | "
                         f"{bm:.2f} ({100 * b[clock]['phase_shares'][phase]:.0f}%) | "
                         f"{_f(stage['ratio'][clock]['phases'][phase])} |")
        lines.append("")
    lines += ["### Fill, evaluation, checkpoint", "", "| | ours | bare torch | ours / bare |", "|---|---:|---:|---:|"]
    rows = [("fill to learning_starts: transitions/s", result["fill"]["ours"]["transitions_per_s"][clock],
             result["fill"]["bare"]["transitions_per_s"][clock], 0)]
    ev = result["evaluation"]
    rows += [("evaluation: s", ev["ours"]["plain_s"][clock], ev["bare"]["plain_s"][clock], 3),
             ("evaluation with figure: s (warm)", ev["ours"]["figure_s"][clock], ev["bare"]["figure_s"][clock], 3)]
    for point in result["checkpoints"]:
        rows.append((f"checkpoint save at {point['ours']['buffer_size']:,} transitions: s "
                     f"({point['ours']['file_mb']:.0f} MB)", point["ours"]["seconds"][clock],
                     point["bare"]["seconds"][clock], 2))
    for label, ours_v, bare_v, digits in rows:
        ratio = _f(ours_v / bare_v if bare_v else None)
        lines.append(f"| {label} | {_f(ours_v, digits)} | {_f(bare_v, digits)} | {ratio} |")
    sched, proj = result["schedule"], result["projection"]
    lines += ["", f"### Projected full run ({sched['episodes']:,} episodes, {sched['update_rounds']:,} update rounds, "
              f"{sched['evaluations']} evaluations ({sched['figures']} with figure), "
              f"{sched['checkpoints']} checkpoints)",
              "", "| minutes | ours (cpu) | bare (cpu) | ours / bare (cpu) | ours (wall) | bare (wall) |",
              "|---|---:|---:|---:|---:|---:|"]
    for key, label in (("fill_min", "fill to learning_starts"), ("training_min", "collection + update rounds"),
                       ("evaluation_min", "evaluations"), ("checkpoint_min", "checkpoints"),
                       ("total_min", "**total**")):
        oc, bc = proj["ours"]["cpu"][key], proj["bare"]["cpu"][key]
        lines.append(f"| {label} | {oc:.2f} | {bc:.2f} | {_f(oc / bc if bc else None)} | "
                     f"{proj['ours']['wall'][key]:.2f} | {proj['bare']['wall'][key]:.2f} |")
    g = result["goals"]
    lines += ["", f"Goals ({head} clock): projected paper run {g['projected_minutes']['value']:.1f} min "
              f"(≤ {g['projected_minutes']['max']:.0f}: {'met' if g['projected_minutes']['met'] else 'NOT met'}); "
              f"ours / bare {g['ratio_ours_bare']['value']:.2f}× "
              f"(≤ {g['ratio_ours_bare']['max']}: {'met' if g['ratio_ours_bare']['met'] else 'NOT met'}); "
              f"per update round (last stage) {g['ratio_round']['value']:.2f}× "
              f"(≤ {g['ratio_round']['max']}: {'met' if g['ratio_round']['met'] else 'NOT met'})."]
    return "\n".join(lines)


def profile_markdown(tables: dict[str, list]) -> str:
    lines = []
    for impl, rows in tables.items():
        lines += [f"### torch.profiler, {impl}: top ops by self CPU time", "", "| op | calls | ms / env step | share |",
                  "|---|---:|---:|---:|"]
        lines += [f"| `{r['op']}` | {r['calls']} | {r['self_cpu_ms_per_step']:.3f} | {100 * r['share']:.1f}% |"
                  for r in rows]
        lines.append("")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. env=free algorithm=maddpg")
    parser.add_argument("--episodes", type=int, default=1000, help="episodes per timed block (default 1000)")
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks per implementation and stage (>= 3)")
    parser.add_argument("--warmup-episodes", type=int, default=100, help="untimed episodes after the first fill")
    parser.add_argument("--stages", nargs="+", choices=("early", "full"), default=["early", "full"],
                        help="early: just past learning_starts; full: buffer filled to capacity first")
    parser.add_argument("--evals", type=int, default=3, help="timed evaluations per implementation")
    parser.add_argument("--saves", type=int, default=2, help="timed checkpoint saves per implementation and stage")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--clock", choices=("cpu", "wall"), default=None,
                        help="headline clock (default: cpu with one thread, else wall)")
    parser.add_argument("--profile", type=int, default=0, metavar="STEPS",
                        help="also profile STEPS env steps (with their rounds) of each implementation")
    parser.add_argument("--quick", action="store_true", help="experiment=smoke, tiny blocks: a smoke test")
    parser.add_argument("--out", type=Path, default=None, help=f"JSON output (default {RESULTS}; none with --quick)")
    args = parser.parse_args(argv)
    if args.quick:
        args.overrides = [*QUICK_OVERRIDES, *args.overrides]
        args.episodes, args.warmup_episodes = min(args.episodes, 20), min(args.warmup_episodes, 20)
        args.evals, args.saves = min(args.evals, 2), 1
    if args.repeats < 3:
        parser.error(f"--repeats must be >= 3, got {args.repeats}")
    if args.episodes < 1 or args.threads < 1:
        parser.error("--episodes and --threads must be >= 1")
    if args.out is None and not args.quick:
        args.out = RESULTS
    args.clock = args.clock or ("cpu" if args.threads == 1 else "wall")
    return args


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    overrides = [*BASE_OVERRIDES, f"num_threads={args.threads}", *args.overrides]
    cfg = compose(overrides)
    args.synchronize = str(cfg.device).startswith("cuda")
    sched = schedule(cfg)
    with tempfile.TemporaryDirectory(prefix="train_throughput_") as tmp:
        pairs, fills, fast_forward = {}, {}, {}
        for name in [stage for stage in ("early", "full") if stage in args.stages]:
            pairs[name] = build(cfg, Path(tmp) / name)
            torch.set_num_threads(args.threads)  # the trainer sets cfg.num_threads; keep ours
            note(f"{name}: filling both buffers to learning_starts={sched['learning_starts']:,}")
            fills[name] = {impl: fill(t, sched["learning_starts"], args.synchronize) for impl, t in pairs[name].items()}
            if name == "full":
                note(f"{name}: fast-forward, filling both buffers to {sched['capacity']:,} transitions")
                fast_forward = {impl: fill(t, sched["capacity"], args.synchronize, sched["update_every"])
                                for impl, t in pairs[name].items()}
            for trainer in pairs[name].values():
                run_block(trainer, args.warmup_episodes, args.synchronize)
        stages = run_stages(pairs, args)
        first, last = pairs[next(iter(pairs))], pairs[list(pairs)[-1]]
        # the policy's cost does not depend on the buffer: one pair is enough
        evaluation = {impl: measure_evaluation(t, args.evals) for impl, t in first.items()}
        checkpoints = [{impl: measure_checkpoint(t, args.saves) for impl, t in pair.items()} for pair in pairs.values()]
        tables = profile(last, args.profile) if args.profile else None
        fill_rate = fills[next(iter(fills))]
        del pairs, first, last
    projection = {impl: {clock: project(impl, clock, sched, fill_rate, stages, evaluation, checkpoints)
                         for clock in ("cpu", "wall")} for impl in IMPLS}
    head = args.clock
    # the training loop's ratio where the paper run spends its rounds: the last stage measured
    last_stage = stages[list(stages)[-1]]
    result = {
        "benchmark": "train_throughput",
        "machine": machine_info(torch.get_num_threads(), str(cfg.device)),
        "settings": {"overrides": overrides, "episodes_per_block": args.episodes, "repeats": args.repeats,
                     "warmup_episodes": args.warmup_episodes, "stages": list(stages), "headline_clock": head,
                     "clock_note": "cpu = time.process_time() of this process (with one thread, immune to being "
                                   "descheduled on a shared machine); wall = time.perf_counter()",
                     "quick": args.quick},
        "schedule": sched,
        "fill": fill_rate,
        "fills_by_stage": fills,
        "fast_forward_fill": fast_forward,
        "stages": stages,
        "evaluation": evaluation,
        "checkpoints": checkpoints,
        "projection": projection,
        "ratio": {"projected_total": {c: projection["ours"][c]["total_min"] / projection["bare"][c]["total_min"]
                                      for c in ("cpu", "wall")},
                  "ms_per_round_last_stage": {c: last_stage["ratio"][c]["ms_per_round"] for c in ("cpu", "wall")}},
        "profile": tables,
    }
    result["goals"] = {
        "projected_minutes": _goal(projection["ours"][head]["total_min"], GOALS["projected_minutes_max"]),
        "ratio_ours_bare": _goal(result["ratio"]["projected_total"][head], GOALS["ratio_ours_bare_max"]),
        "ratio_round": _goal(result["ratio"]["ms_per_round_last_stage"][head], GOALS["ratio_round_max"]),
    }
    print(markdown(result))
    if tables:
        print()
        print(profile_markdown(tables))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"\nwrote {args.out}")
    return result


def _goal(value: float, maximum: float) -> dict[str, Any]:
    return {"value": value, "max": maximum, "met": bool(value <= maximum)}


if __name__ == "__main__":
    main()
