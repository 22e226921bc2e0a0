"""The training round of two git revisions side by side: ``train_throughput.py`` of each, one core each, cores swapped.

Two revisions of this repository cannot be imported in one process, so each runs its own
``benchmarks/train_throughput.py`` from a ``git worktree``, both at once, each pinned to one core (``taskset``), and
the pair repeats with the cores swapped: a host that slows one core, or slows down during a pair, weighs on both
revisions alike. The ratio of each pair (revision B over A) is the headline; its median over pairs is printed with
every pair's, and all of it is written to JSON.

Usage::

    python benchmarks/compare_revisions.py 078aa3f HEAD --pairs 4 -- algorithm.update_mode=batched \\
        --stages early --episodes 500 --repeats 3 --evals 1 --saves 1

Everything after ``--`` goes to ``train_throughput.py`` (both revisions must accept it). Needs two cores, ``taskset``
and ``git``; the worktrees go under ``--workdir`` and are removed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "compare_revisions.json"


def worktree(label: str, revision: str, root: Path) -> Path:
    """A detached checkout of ``revision`` under ``root``, in a folder named ``label``."""
    path = root / label
    done = subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "--force", str(path), revision],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise ValueError(f"cannot check out revision {revision!r}: {done.stderr.strip().splitlines()[-1]}")
    return path


def _remove(trees: Iterable[Path], root: Path) -> None:
    for tree in trees:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], capture_output=True)
    shutil.rmtree(root, ignore_errors=True)


def run_pair(trees: dict[str, Path], cores: dict[str, int], args: list[str], out: Path) -> dict[str, dict]:
    """Both revisions' ``train_throughput.py`` at once, each on its core; their JSON results by label."""
    procs = {}
    for label, tree in trees.items():
        result = out / f"{label}_{cores[label]}.json"
        env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
        command = ["taskset", "-c", str(cores[label]), sys.executable, "benchmarks/train_throughput.py",
                   *args, "--out", str(result)]
        procs[label] = (subprocess.Popen(command, cwd=tree, env=env, stdout=subprocess.DEVNULL,
                                            stderr=subprocess.PIPE, text=True), result)
    results = {}
    for label, (proc, result) in procs.items():
        _, stderr = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"train_throughput.py of revision {label} failed ({proc.returncode}): {stderr[-2000:]}")
        results[label] = json.loads(result.read_text())
    return results


def round_ms(result: dict, stage: str) -> tuple[float, float]:
    """The all-inclusive training round and its update phase, ms (CPU clock), of ``ours`` at ``stage``."""
    cpu = result["stages"][stage]["ours"]["cpu"]
    return cpu["ms_per_round"], cpu["phase_ms_per_round"]["update"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ours, theirs = (argv[: argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", help="the reference revision")
    parser.add_argument("b", help="the revision measured against it")
    parser.add_argument("--pairs", type=int, default=4, help="side-by-side runs, cores swapped each time (>= 2)")
    parser.add_argument("--stage", default="early", help="the train_throughput stage to compare")
    parser.add_argument("--workdir", type=Path, default=None, help="where the worktrees go (a temporary folder)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(ours)
    if args.pairs < 2:
        parser.error(f"--pairs must be at least 2 (one per core order), got {args.pairs}")
    if os.cpu_count() is None or os.cpu_count() < 2 or shutil.which("taskset") is None:
        parser.error("needs two cores and taskset")
    root = Path(tempfile.mkdtemp(prefix="revisions_", dir=args.workdir))
    trees: dict[str, Path] = {}
    rows = []
    try:
        for label, revision in (("a", args.a), ("b", args.b)):
            trees[label] = worktree(label, revision, root)
        for pair in range(args.pairs):
            cores = {"a": pair % 2, "b": 1 - pair % 2}
            results = run_pair(trees, cores, theirs, root)
            (a_round, a_update), (b_round, b_update) = (round_ms(results[r], args.stage) for r in ("a", "b"))
            rows.append({"pair": pair, "cores": cores, "round_ms": {"a": a_round, "b": b_round},
                         "update_ms": {"a": a_update, "b": b_update},
                         "round_ratio": b_round / a_round, "update_ratio": b_update / a_update})
            print(f"pair {pair + 1}/{args.pairs} (cores {cores}): round {b_round:.2f} vs {a_round:.2f} ms "
                  f"({b_round / a_round:.3f}x), update {b_update:.2f} vs {a_update:.2f} ms "
                  f"({b_update / a_update:.3f}x)", flush=True)
    except ValueError as error:  # a revision git cannot check out
        print(f"compare_revisions: {error}", file=sys.stderr)
        return 2
    finally:
        _remove(trees.values(), root)
    summary = {key: statistics.median(row[key] for row in rows) for key in ("round_ratio", "update_ratio")}
    print(f"\n| {args.b} / {args.a} | median over {len(rows)} pairs | pairs |\n|---|---:|---|")
    for key in ("round_ratio", "update_ratio"):
        print(f"| {key.split('_')[0]} | {summary[key]:.3f}x | {', '.join(f'{row[key]:.3f}' for row in rows)} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"benchmark": "compare_revisions", "a": args.a, "b": args.b, "stage": args.stage,
                                    "train_throughput_args": theirs, "pairs": rows, "median": summary}, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
