"""The classical and random baselines on the three scenarios: SPEC §3's metrics over 200 episodes.

Policies:

* ``olfati_saber``: :class:`flock_torchrl.policies.OlfatiSaberController` with its defaults (the baseline).
* ``olfati_saber_literal`` (reference for the adaptations): SPEC §8 taken literally in metres, with
  Olfati-Saber's typical gains (``length_scale=1``, ``c1β = 4.5``, ``c1γ = 1.2``, ``c2γ = 2√1.2``, no lookahead,
  ``R_k = ρ_o``).
* ``random``: :class:`flock_torchrl.policies.RandomPolicy`, uniform forces in the action box.

Every policy meets the same episodes: one ``FlockingEnv(num_envs=episodes, seed=seed)`` per scenario, re-seeded
before each policy, one 60-step rollout. Prints a Markdown table, writes ``benchmarks/results/baseline_metrics.json``
and the figures ``docs/figures/olfati_saber_<scenario>.png`` and ``docs/figures/olfati_saber_static.gif``.

Usage::

    python benchmarks/baseline_metrics.py                    # 200 episodes, seed 123
    python benchmarks/baseline_metrics.py --episodes 32 --out /tmp/b.json --figures /tmp/figs
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import torch

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.metrics import episode_metrics
from flock_torchrl.plotting import plot_trajectories, save_episode_gif
from flock_torchrl.policies import OlfatiSaberController, RandomPolicy

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "baseline_metrics.json"
FIGURES = ROOT / "docs" / "figures"
SCENARIOS = ("free", "static", "dynamic")
POLICIES = ("olfati_saber", "olfati_saber_literal", "random")
COLUMNS = ("success", "ccbrr", "ccbro", "mdbrt", "mdbrr", "connectivity", "episode_return")


def make_policy(name: str, env: FlockingEnv, seed: int):
    if name == "olfati_saber":
        return OlfatiSaberController(env.config)
    if name == "olfati_saber_literal":
        return OlfatiSaberController(
            env.config, length_scale=1.0, c1_beta=4.5, c1_gamma=1.2, c2_gamma=2 * math.sqrt(1.2), lookahead=0.0,
            beta_radius=env.config.rho_o,
        )
    if name == "random":
        return RandomPolicy(env.full_action_spec, generator=torch.Generator().manual_seed(seed))
    raise ValueError(f"unknown policy {name!r}")


def evaluate(scenario: str, policy_name: str, episodes: int, seed: int) -> tuple[dict, object, FlockingEnv]:
    env = FlockingEnv(num_envs=episodes, scenario=scenario, seed=seed)
    policy = make_policy(policy_name, env, seed)
    start = time.perf_counter()
    with torch.no_grad():
        rollout = env.rollout(env.config.max_steps, policy, break_when_any_done=False)
    elapsed = time.perf_counter() - start
    metrics = episode_metrics(rollout, env.config)
    metrics["rollout_seconds"] = elapsed
    return metrics, rollout, env


def markdown_table(results: dict[str, dict[str, dict]]) -> str:
    header = "| policy | scenario | " + " | ".join(COLUMNS) + " |"
    lines = [header, "|" + "---|" * (len(COLUMNS) + 2)]
    for policy, by_scenario in results.items():
        for scenario, m in by_scenario.items():
            cells = " | ".join(f"{m[c]:.3f}" for c in COLUMNS)
            lines.append(f"| {policy} | {scenario} | {cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--figures", type=Path, default=FIGURES, help="folder of the figures ('' to skip)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    results: dict[str, dict[str, dict]] = {policy: {} for policy in POLICIES}
    for scenario in SCENARIOS:
        for policy in POLICIES:
            metrics, rollout, env = evaluate(scenario, policy, args.episodes, args.seed)
            results[policy][scenario] = metrics
            if policy == "olfati_saber" and str(args.figures):
                args.figures.mkdir(parents=True, exist_ok=True)
                fig = plot_trajectories(rollout, env.config, env_index=0, title=f"Olfati-Saber, {scenario}")
                fig.savefig(args.figures / f"olfati_saber_{scenario}.png", dpi=100)
                if scenario == "static":
                    save_episode_gif(rollout, env.config, args.figures / "olfati_saber_static.gif", env_index=0)

    table = markdown_table(results)
    print(table)
    payload = {
        "benchmark": "baseline_metrics",
        "episodes": args.episodes,
        "seed": args.seed,
        "threads": args.threads,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "note": "means over episodes; one 60-step episode per env; metrics of flock_torchrl.metrics.episode_metrics",
        "results": results,
        "markdown": table,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
