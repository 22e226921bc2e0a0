"""Quality-bar metrics of the checkpoints a training run kept, against training episodes, for groups of runs.

For each ``LABEL=RUN_DIR`` (repeat a label for the seeds of one setting), every ``checkpoints/episode_*.pt`` whose
episode count is a multiple of ``--every`` flies the same fresh episodes (``flock-eval``'s evaluation loop, in the
env the run was trained in); the Olfati-Saber controller flies them too, once per scenario. The figure has one
panel per metric: per label the mean over its runs and the band between the lowest and the highest run; the
controller is the dashed line. The numbers go to JSON beside the figure.

Validation episodes (the default seed 2024) keep the test episodes of :mod:`flock_torchrl.analysis.bar_report`
unseen.

Usage::

    python -m flock_torchrl.analysis.checkpoint_curves "index (round 3)=runs/round3/per_maddpg_dynamic_seed0" \\
        "nearest (round 4)=runs/round4/per_maddpg_dynamic_seed0" --out docs/figures/obstacle_order_dynamic.png
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from collections import defaultdict
from pathlib import Path

import torch

from flock_torchrl.analysis.episodes import split_labels
from flock_torchrl.evaluation import evaluate_baseline_for, evaluate_checkpoint
from flock_torchrl.checkpoint import load_checkpoint

EPISODE_FILE = re.compile(r"episode_(\d+)\.pt$")
METRICS = ("ccbro", "success", "ccbrr", "connectivity")


def kept_checkpoints(run_dir: Path, every: int) -> list[tuple[int, Path]]:
    """``(episodes, path)`` of the run's periodic checkpoints at multiples of ``every``, in training order.

    Raises:
        FileNotFoundError: naming ``run_dir`` when it kept none at those multiples.
    """
    found = []
    for path in (run_dir / "checkpoints").glob("episode_*.pt"):
        episodes = int(EPISODE_FILE.search(path.name).group(1))
        if episodes % every == 0:
            found.append((episodes, path))
    if not found:
        raise FileNotFoundError(f"no checkpoints/episode_*.pt at multiples of {every} under {run_dir}")
    return sorted(found)


def run_curve(kept: list[tuple[int, Path]], episodes: int, seed: int) -> dict[str, list[float]]:
    """The metrics of one run's ``kept`` checkpoints: ``{"episodes": [...], "ccbro": [...], ...}``."""
    curve: dict[str, list[float]] = defaultdict(list)
    for trained, path in kept:
        metrics = evaluate_checkpoint(path, episodes, seed)
        curve["episodes"].append(trained)
        for name in METRICS:
            curve[name].append(metrics[name])
    return dict(curve)


def plot(groups: dict[str, list[dict]], references: dict[str, dict], metrics: list[str], out: Path) -> None:
    """One panel per metric: per label the mean over its runs and the runs' min-max band; the controller dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        for label, curves in groups.items():
            steps = sorted(set.intersection(*(set(c["episodes"]) for c in curves)))
            values = torch.tensor([[c[metric][c["episodes"].index(s)] for s in steps] for c in curves])
            line, = ax.plot(steps, values.mean(0), label=f"{label} ({len(curves)} runs)")
            ax.fill_between(steps, values.min(0).values, values.max(0).values, color=line.get_color(), alpha=0.2)
        for scenario, reference in references.items():
            ax.axhline(reference[metric], color="k", ls="--", lw=1, label=f"Olfati-Saber ({scenario})")
        ax.set(title=metric.upper() if metric.startswith("cc") else metric, xlabel="training episodes")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    parser.add_argument("--every", type=int, default=4000, help="evaluate checkpoints at multiples of this")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=2024, help="env seed of the episodes (2024: validation)")
    parser.add_argument("--metrics", nargs="+", default=["ccbro", "success"], choices=METRICS)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True, help="figure path; the JSON goes beside it")
    args = parser.parse_args(argv)
    labelled = split_labels(parser, args.runs)
    if args.every < 1 or args.episodes < 1:
        parser.error(f"--every and --episodes must be >= 1, got {args.every} and {args.episodes}")
    torch.set_num_threads(args.threads)
    groups: dict[str, list[dict]] = defaultdict(list)
    references: dict[str, dict] = {}
    for label, run in labelled:
        kept = kept_checkpoints(Path(run), args.every)
        groups[label].append({"run": run, **run_curve(kept, args.episodes, args.seed)})
        first = kept[0][1]
        scenario = load_checkpoint(first)["config"]["env"]["scenario"]
        if scenario not in references:
            references[scenario] = evaluate_baseline_for(first, "olfati_saber", args.episodes, args.seed)
        print(f"{label}: {run} done", file=sys.stderr, flush=True)
    plot(groups, references, args.metrics, args.out)
    result = {"settings": vars(args) | {"out": str(args.out)}, "groups": groups, "olfati_saber": references}
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=1))
    for label, curves in groups.items():
        finals = {m: sum(c[m][-1] for c in curves) / len(curves) for m in METRICS}
        print(f"{label}: last kept checkpoint, mean of {len(curves)} runs: "
              + ", ".join(f"{m} {v:.3f}" for m, v in finals.items()))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
