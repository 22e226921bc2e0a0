"""When in an episode the safety violations happen: collisions, obstacle contacts, broken chains and wall impacts
per step, for several policies.

For each ``LABEL=CHECKPOINT`` (a path or ``pretrained:<name>``) and the Olfati-Saber controller, flies the same
fresh episodes (``flock-eval``'s evaluation loop) and computes, at every step ``t``, averaged over the episodes:

* the robot pairs closer than ρ_n (CCBRR is the sum of this curve);
* the robot-obstacle pairs closer than ρ_o (CCBRO is the sum of this curve);
* the fraction of episodes whose communication graph is disconnected;
* the speed the arena walls took from the robots (mean over robots): braking on a wall shows up here.

Writes a four-panel figure and the curves as JSON.

Usage::

    python -m flock_torchrl.analysis.violation_timeline \\
        paper=runs/paper_reward/static_per_maddpg_s0/checkpoints/last.pt margins=pretrained:static_per_maddpg \\
        --out docs/figures/violations_static.png
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tensordict.nn import TensorDictModuleBase

from flock_torchrl.analysis.episodes import policies_on_episodes, split_labels
from flock_torchrl.envs import FlockingEnv
from flock_torchrl.metrics import is_connected, pairwise_distances
from flock_torchrl.metrics.graph import upper_pairs


def timeline(policy: TensorDictModuleBase, env: FlockingEnv) -> dict[str, list[float]]:
    """Per-step means over the episodes of the four quantities in the module docstring."""
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.config.max_steps, policy, break_when_any_done=False)
    pos = rollout["next", "state", "robot_pos"]  # [B, T, N, 2]
    obstacles = rollout["next", "state", "obstacle_pos"]  # [B, T, M, 2]
    dist = pairwise_distances(pos, pos)
    collisions = (dist[..., upper_pairs(pos.shape[-2])] < env.config.rho_n).sum(-1).float().mean(0)
    contacts = (pairwise_distances(pos, obstacles) < env.config.rho_o).flatten(-2).sum(-1).float().mean(0)
    disconnected = (~is_connected(dist <= env.config.rho_c)).float().mean(0)
    wall_impact = -rollout["next", "agents", "info", "reward_wall"].squeeze(-1).mean((0, 2))
    return {"collisions": collisions.tolist(), "obstacle_contacts": contacts.tolist(),
            "disconnected": disconnected.tolist(), "wall_impact": wall_impact.tolist()}


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+", metavar="LABEL=CHECKPOINT")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--out", type=Path, required=True, help="figure path (.png); the JSON goes beside it")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    labelled = split_labels(parser, args.policies)
    curves: dict[str, dict[str, list[float]]] = {}
    for label, policy, env in policies_on_episodes(labelled, args.episodes, args.seed):
        curves[label] = timeline(policy, env)
    plot(curves, args.out, env.config.scenario)
    args.out.with_suffix(".json").write_text(json.dumps(
        {"episodes": args.episodes, "seed": args.seed, "policies": args.policies, "curves": curves}, indent=1))
    for label, c in curves.items():
        connectivity = 1 - sum(c["disconnected"]) / len(c["disconnected"])
        print(f"{label:>14}: CCBRR {sum(c['collisions']):6.2f}  CCBRO {sum(c['obstacle_contacts']):5.2f}  "
              f"connectivity {connectivity:.3f}  wall impact {sum(c['wall_impact']):5.2f} m/s")
    return 0


def plot(curves: dict[str, dict[str, list[float]]], out: Path, scenario: str) -> None:
    """The four curves of every policy, one panel each, saved to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    panels = (
        ("collisions", "pairs closer than ρ_n\nper episode", "CCBRR"),
        ("obstacle_contacts", "robot-obstacle pairs\ncloser than ρ_o", "CCBRO"),
        ("disconnected", "fraction of episodes\ndisconnected", None),
        ("wall_impact", "speed stopped by\nthe walls (m/s)", None),
    )
    for ax, (key, ylabel, total) in zip(axes, panels):
        for label, c in curves.items():
            steps = range(1, len(c[key]) + 1)
            ax.plot(steps, c[key], label=f"{label} ({total} {sum(c[key]):.2f})" if total else label)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
    axes[0].set_title(f"When the violations happen ({scenario})")
    axes[-1].set_xlabel("step")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
