"""The classical and random baselines on the three scenarios: the evaluation metrics over 200 episodes.

Policies:

* ``olfati_saber``: :class:`flock_torchrl.policies.OlfatiSaberController` with its defaults (the baseline).
* ``olfati_saber_literal`` (reference for the adaptations): Olfati-Saber's algorithm taken literally in metres,
  with his typical gains (``length_scale=1``, ``c1β = 4.5``, ``c1γ = 1.2``, ``c2γ = 2√1.2``, no lookahead,
  ``R_k = ρ_o``).
* ``random``: :class:`flock_torchrl.policies.RandomPolicy`, uniform forces in the action box.

Every policy meets the same episodes: one ``FlockingEnv(num_envs=episodes, seed=seed)`` per scenario, re-seeded
before each policy, one 60-step rollout. Prints a Markdown table, writes ``benchmarks/results/baseline_metrics.json``
and the figures ``docs/figures/olfati_saber_<scenario>.png`` and ``docs/figures/olfati_saber_static.gif`` (both
below the working directory).

Usage::

    python -m flock_torchrl.analysis.baseline_metrics            # 200 episodes, seed 123
    python -m flock_torchrl.analysis.baseline_metrics --episodes 32 --out /tmp/b.json --figures /tmp/figs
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
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.metrics import episode_metrics
from flock_torchrl.plotting import plot_trajectories, save_episode_gif
from flock_torchrl.policies import OlfatiSaberController, RandomPolicy

LITERAL_GAINS = dict(length_scale=1.0, c1_beta=4.5, c1_gamma=1.2, c2_gamma=2 * math.sqrt(1.2), lookahead=0.0)
"""Olfati-Saber's own gains and units, no lookahead: the reference the controller's adaptations are measured by."""

# Below the working directory, like flock-report's --out.
RESULTS = Path("benchmarks") / "results" / "baseline_metrics.json"
FIGURES = Path("docs") / "figures"
SCENARIOS = ("free", "static", "dynamic")
POLICIES = ("olfati_saber", "olfati_saber_literal", "random")
COLUMNS = ("success", "ccbrr", "ccbro", "mdbrt", "mdbrr", "connectivity", "episode_return")


def make_policy(name: str, env: FlockingEnv, seed: int) -> TensorDictModuleBase:
    """The policy ``name`` (one of :data:`POLICIES`) for ``env``; ``seed`` seeds the random one.

    Examples:
        >>> env = FlockingEnv(num_envs=2, scenario="free", seed=0)
        >>> type(make_policy("olfati_saber_literal", env, 0)).__name__
        'OlfatiSaberController'
    """
    if name == "olfati_saber":
        return OlfatiSaberController(env.config)
    if name == "olfati_saber_literal":
        return OlfatiSaberController(env.config, beta_radius=env.config.rho_o, **LITERAL_GAINS)
    if name == "random":
        return RandomPolicy(env.full_action_spec, generator=torch.Generator().manual_seed(seed))
    raise ValueError(f"unknown policy {name!r}; expected one of {list(POLICIES)}")


def evaluate(scenario: str, policy_name: str, episodes: int, seed: int) -> tuple[dict, TensorDictBase, FlockingEnv]:
    """One rollout of ``policy_name`` on ``episodes`` fresh episodes: its metrics (and rollout time), the rollout
    and the env."""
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
    """One row per (policy, scenario) with the :data:`COLUMNS` metrics."""
    header = "| policy | scenario | " + " | ".join(COLUMNS) + " |"
    lines = [header, "|" + "---|" * (len(COLUMNS) + 2)]
    for policy, by_scenario in results.items():
        for scenario, m in by_scenario.items():
            cells = " | ".join(f"{m[c]:.3f}" for c in COLUMNS)
            lines.append(f"| {policy} | {scenario} | {cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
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
