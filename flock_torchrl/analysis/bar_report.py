"""The quality bar for the shipped PER-MADDPG policies, checked on fresh episodes.

For each scenario, ``checkpoint=pretrained:<scenario>_per_maddpg`` and the Olfati-Saber controller fly the
same episodes (``flock-eval``'s own evaluation loop: ``eval.seed`` 123, never used in training). The bar
(:class:`flock_torchrl.metrics.QualityBar`):

* success ≥ 0.95 (free), ≥ 0.90 (static), ≥ 0.85 (dynamic);
* CCBRR ≤ 0.5 robot-pair-steps per episode;
* CCBRO no higher than the Olfati-Saber controller's on the same episodes;
* connectivity ≥ 0.95;

and for a policy trained with more than three robots (``QualityBar.for_flock``), success ≥ 0.90 / 0.85 / 0.80,
CCBRR ≤ 1.0 and connectivity ≥ 0.90.

Prints a Markdown table with a pass/fail cell per criterion and writes ``benchmarks/results/quality_bar.json``
(below the working directory), the shipped policies' record. A checkpoint other than the shipped one can be checked
with ``--checkpoint SCENARIO=PATH``; its JSON is written only where ``--out`` says (never over that record).

``--sets K`` then repeats the check on K more fresh sets of as many episodes (env seeds ``--sets-seed`` onwards,
used nowhere else): how often each criterion holds on other episodes than the test ones, and the learned CCBRO
minus the controller's, mean and standard deviation over the sets.

Usage::

    python -m flock_torchrl.analysis.bar_report                  # 300 episodes, seed 123
    python -m flock_torchrl.analysis.bar_report --checkpoint free=runs/x/checkpoints/best.pt --out /tmp/q.json
    python -m flock_torchrl.analysis.bar_report --sets 10        # and 10 more sets of 300 (seeds 7001-7010)
    python -m flock_torchrl.analysis.bar_report --scenarios free --checkpoint free=pretrained:free_per_maddpg_n6
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import torch

from flock_torchrl.evaluation import evaluate_baseline_for, evaluate_checkpoint, resolve_checkpoint
from flock_torchrl.files import write_text_atomically
from flock_torchrl.metrics import QualityBar
from flock_torchrl.checkpoint import load_checkpoint

RESULTS = Path("benchmarks") / "results" / "quality_bar.json"  # below the working directory, like flock-report's --out
SCENARIOS = tuple(QualityBar().min_success)  # the scenarios the bar has thresholds for


def check_scenario(scenario: str, checkpoint: str, episodes: int, seed: int) -> dict:
    """The bar for ``checkpoint`` on ``scenario``: both policies' metrics, the criteria met, and whether all are.

    Examples:
        >>> r = check_scenario("free", "pretrained:free_per_maddpg", episodes=4, seed=0)
        >>> sorted(r["passed"]) == ["ccbro", "ccbrr", "connectivity", "success"]
        True
    """
    payload = load_checkpoint(resolve_checkpoint(checkpoint))
    learned = evaluate_checkpoint(checkpoint, episodes, seed)
    reference = evaluate_baseline_for(checkpoint, "olfati_saber", episodes, seed)
    n_robots = payload["config"]["env"]["n_robots"]
    bar = QualityBar.for_flock(n_robots)
    passed = bar.criteria(learned, reference, scenario)
    return {"checkpoint": checkpoint, "trained_episodes": payload["counters"]["episodes"], "n_robots": n_robots,
            "min_success": bar.min_success[scenario], "learned": learned, "olfati_saber": reference,
            "passed": passed, "all_passed": all(passed.values())}


def markdown_table(results: dict[str, dict]) -> str:
    """One row per scenario of :func:`check_scenario` results: each criterion's value with ✓ or ✗."""
    lines = ["| scenario | success | CCBRR | CCBRO (Olfati-Saber) | connectivity | bar met |", "|---|---|---|---|---|---|"]
    for scenario, r in results.items():
        m, ref, ok = r["learned"], r["olfati_saber"], r["passed"]

        def mark(key: str) -> str:
            return "✓" if ok[key] else "✗"

        lines.append(
            f"| {scenario} | {m['success']:.3f} {mark('success')} (≥ {r['min_success']}) "
            f"| {m['ccbrr']:.2f} {mark('ccbrr')} | {m['ccbro']:.2f} {mark('ccbro')} ({ref['ccbro']:.2f}) "
            f"| {m['connectivity']:.3f} {mark('connectivity')} | {'yes' if r['all_passed'] else 'no'} |"
        )
    return "\n".join(lines)


def repeated_sets(scenario: str, checkpoint: str, episodes: int, seeds: range) -> dict:
    """The bar on several fresh episode sets: per criterion the fraction of sets met, and CCBRO minus the
    controller's (mean and standard deviation over the sets).

    Examples:
        >>> r = repeated_sets("free", "pretrained:free_per_maddpg", episodes=4, seeds=range(40, 42))
        >>> r["seeds"], len(r["sets"])
        ([40, 41], 2)
    """
    runs = [check_scenario(scenario, checkpoint, episodes, seed) for seed in seeds]
    gaps = torch.tensor([r["learned"]["ccbro"] - r["olfati_saber"]["ccbro"] for r in runs])
    return {
        "seeds": list(seeds),
        "met_fraction": {key: sum(r["passed"][key] for r in runs) / len(runs) for key in runs[0]["passed"]},
        "all_met_fraction": sum(r["all_passed"] for r in runs) / len(runs),
        "ccbro_gap_mean": gaps.mean().item(),
        "ccbro_gap_std": gaps.std().item() if len(runs) > 1 else 0.0,
        "sets": [{"seed": seed, **r} for seed, r in zip(seeds, runs)],
    }


def sets_table(sets: dict[str, dict]) -> str:
    """One row per scenario of :func:`repeated_sets` results: the fraction of sets meeting each criterion."""
    n = len(next(iter(sets.values()))["seeds"])
    lines = [f"Met on {n} more fresh sets (fraction of sets)", "",
             "| scenario | success | CCBRR | CCBRO | connectivity | all four | CCBRO − Olfati-Saber |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for scenario, r in sets.items():
        f = r["met_fraction"]
        lines.append(f"| {scenario} | {f['success']:.1f} | {f['ccbrr']:.1f} | {f['ccbro']:.1f} | "
                     f"{f['connectivity']:.1f} | {r['all_met_fraction']:.1f} | "
                     f"{r['ccbro_gap_mean']:+.2f} ± {r['ccbro_gap_std']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--checkpoint", action="append", default=[], metavar="SCENARIO=PATH",
                        help="check PATH instead of the shipped policy of SCENARIO (repeatable)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS,
                        help="the scenarios to check (default: all three)")
    parser.add_argument("--sets", type=int, default=0, help="repeat on this many more fresh episode sets")
    parser.add_argument("--sets-seed", type=int, default=7001, help="env seed of the first extra set")
    parser.add_argument("--out", type=Path, default=None,
                        help=f"JSON output (default {RESULTS} for the shipped policies; none with --checkpoint)")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.sets < 0:
        parser.error(f"--episodes must be >= 1 and --sets >= 0, got {args.episodes} and {args.sets}")
    torch.set_num_threads(args.threads)
    checkpoints = {s: f"pretrained:{s}_per_maddpg" for s in args.scenarios}
    for item in args.checkpoint:
        scenario, sep, path = item.partition("=")
        if not sep or scenario not in args.scenarios:
            parser.error(f"--checkpoint wants SCENARIO=PATH with SCENARIO in {sorted(args.scenarios)}, got {item!r}")
        checkpoints[scenario] = path
    results = {s: check_scenario(s, c, args.episodes, args.seed) for s, c in checkpoints.items()}
    table = markdown_table(results)
    print(table)
    out = {"benchmark": "quality_bar", "episodes": args.episodes, "seed": args.seed, "threads": args.threads,
           "torch": torch.__version__, "python": platform.python_version(), "results": results, "markdown": table}
    if args.sets:
        seeds = range(args.sets_seed, args.sets_seed + args.sets)
        out["repeated"] = {s: repeated_sets(s, c, args.episodes, seeds) for s, c in checkpoints.items()}
        out["repeated_markdown"] = sets_table(out["repeated"])
        print("\n" + out["repeated_markdown"])
    destination = args.out if args.out is not None else (None if args.checkpoint else RESULTS)
    if destination is not None:
        write_text_atomically(destination, json.dumps(out, indent=2) + "\n", what="quality bar JSON")
    return 0


if __name__ == "__main__":
    sys.exit(main())
