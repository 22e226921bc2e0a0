"""A set policy flown with flocks of several sizes, against the Olfati-Saber controller on the same episodes.

For each ``--checkpoint SCENARIO=PATH`` (default: the shipped six-robot policy ``free=pretrained:free_per_maddpg_n6``)
and each ``--robots`` N, the checkpoint's deterministic policy and the
controller fly the same ``--episodes`` fresh episodes (env seed ``--seed``) of the env the checkpoint was trained
in with ``env.n_robots=N``; the goal radius and obstacle clearance follow the flock-size rule of
:attr:`flock_torchrl.envs.FlockingConfig.goal_radius`. Only a set policy (``model=deepsets``) flies another N.

Prints a Markdown table, writes ``benchmarks/results/flock_sizes.json`` and the figure
``docs/figures/flock_sizes.png`` (success and CCBRR per N; both paths below the working directory).

Usage::

    python -m flock_torchrl.analysis.flock_sizes                     # N = 3, 6, 10, 20; 200 episodes, seed 9090
    python -m flock_torchrl.analysis.flock_sizes --checkpoint free=runs/x/checkpoints/best.pt --robots 6 10 \\
        --episodes 50 --out /tmp/sizes.json --figure /tmp/sizes.png
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import torch

from flock_torchrl.evaluation import evaluate_baseline_for, evaluate_checkpoint, resolve_checkpoint
from flock_torchrl.checkpoint import load_checkpoint

RESULTS = Path("benchmarks") / "results" / "flock_sizes.json"
FIGURE = Path("docs") / "figures" / "flock_sizes.png"
DEFAULT_CHECKPOINTS = {"free": "pretrained:free_per_maddpg_n6"}
METRICS = ("success", "ccbrr", "ccbro", "connectivity", "mdbrt")


def fly_sizes(checkpoint: str, robots: list[int], episodes: int, seed: int) -> list[dict]:
    """Per N, the learned policy's and the controller's mean metrics on the same fresh episodes.

    Examples:
        >>> rows = fly_sizes("pretrained:free_per_maddpg", [3], episodes=2, seed=0)
        >>> rows[0]["n_robots"], sorted(rows[0])
        (3, ['learned', 'n_robots', 'olfati_saber'])
    """
    rows = []
    for n in robots:
        overrides = {"n_robots": n}
        learned = evaluate_checkpoint(checkpoint, episodes, seed, env_overrides=overrides)
        controller = evaluate_baseline_for(checkpoint, "olfati_saber", episodes, seed, env_overrides=overrides)
        rows.append({"n_robots": n, "learned": {k: learned[k] for k in METRICS},
                     "olfati_saber": {k: controller[k] for k in METRICS}})
    return rows


def markdown_table(results: dict[str, list[dict]]) -> str:
    """One row per scenario and N: the learned policy's metrics, the controller's in parentheses."""
    lines = ["| scenario | N | success | CCBRR | CCBRO | connectivity |", "|---|---:|---:|---:|---:|---:|"]
    for scenario, rows in results.items():
        for row in rows:
            m, c = row["learned"], row["olfati_saber"]
            lines.append(f"| {scenario} | {row['n_robots']} | {m['success']:.3f} ({c['success']:.3f}) | "
                         f"{m['ccbrr']:.2f} ({c['ccbrr']:.2f}) | {m['ccbro']:.2f} ({c['ccbro']:.2f}) | "
                         f"{m['connectivity']:.3f} ({c['connectivity']:.3f}) |")
    return "\n".join(lines)


def plot_sizes(results: dict[str, list[dict]], trained_robots: dict[str, int], path: Path) -> None:
    """Success and CCBRR against N: the learned policies (solid) and the controller (dashed), per scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for (scenario, rows), color in zip(results.items(), ("tab:blue", "tab:orange", "tab:green")):
        sizes = [row["n_robots"] for row in rows]
        for policy, style, label in (("learned", "-o", f"{scenario}: set policy (trained at N = "
                                      f"{trained_robots[scenario]})"), ("olfati_saber", "--s",
                                                                         f"{scenario}: Olfati-Saber")):
            axes[0].plot(sizes, [row[policy]["success"] for row in rows], style, color=color, label=label)
            axes[1].plot(sizes, [row[policy]["ccbrr"] + 0.01 for row in rows], style, color=color)
    axes[0].set(xlabel="robots N", ylabel="success", ylim=(-0.02, 1.02), title="success")
    axes[1].set(xlabel="robots N", ylabel="CCBRR + 0.01 (log)", yscale="log", title="robot contacts per episode")
    for ax in axes:
        ax.set_xticks(sorted({row["n_robots"] for rows in results.values() for row in rows}))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", action="append", default=[], metavar="SCENARIO=PATH",
                        help="fly PATH for SCENARIO (repeatable; default: the shipped six-robot policy)")
    parser.add_argument("--robots", type=int, nargs="+", default=[3, 6, 10, 20])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=9090, help="env seed of the episodes (used nowhere else)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--figure", type=Path, default=FIGURE)
    args = parser.parse_args(argv)
    if args.episodes < 1 or min(args.robots) < 1:
        parser.error(f"--episodes and every --robots must be >= 1, got {args.episodes} and {args.robots}")
    checkpoints = dict(DEFAULT_CHECKPOINTS) if not args.checkpoint else {}
    for item in args.checkpoint:
        scenario, sep, path = item.partition("=")
        if not sep or not path:
            parser.error(f"--checkpoint wants SCENARIO=PATH, got {item!r}")
        checkpoints[scenario] = path
    torch.set_num_threads(args.threads)
    trained = {s: load_checkpoint(resolve_checkpoint(c))["config"]["env"]["n_robots"] for s, c in checkpoints.items()}
    results = {s: fly_sizes(c, args.robots, args.episodes, args.seed) for s, c in checkpoints.items()}
    table = markdown_table(results)
    print(table)
    plot_sizes(results, trained, args.figure)
    out = {"analysis": "flock_sizes", "episodes": args.episodes, "seed": args.seed, "threads": args.threads,
           "checkpoints": checkpoints, "trained_robots": trained, "torch": torch.__version__,
           "python": platform.python_version(), "results": results, "markdown": table}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
