"""Where robot-obstacle contacts happen: while the robot waits inside the goal disk or on the way there, and
whether the obstacle lies next to the target.

For each ``LABEL=CHECKPOINT`` (a path or ``pretrained:<name>``) and the Olfati-Saber controller, flies the same
fresh episodes and splits CCBRO (robot-obstacle pairs closer than ρ_o, summed over the steps) two ways:

* by the robot: inside the goal disk ρ_g ("waiting") or outside it ("transit");
* by the obstacle: its start within ``--near`` metres of the target ("near target") or not.

It also reports the mean speed at the first step of each contact. Prints a table and writes it as JSON.

Usage::

    python -m flock_torchrl.analysis.obstacle_contacts shipped=pretrained:dynamic_per_maddpg --seed 2024 \\
        --out benchmarks/results/obstacle_contacts_dynamic.json
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tensordict.nn import TensorDictModuleBase

from flock_torchrl.analysis.episodes import policies_on_episodes, split_labels
from flock_torchrl.envs import FlockingEnv
from flock_torchrl.metrics import pairwise_distances


def contact_split(policy: TensorDictModuleBase, env: FlockingEnv, near: float) -> dict[str, float]:
    """CCBRO per episode, split by where the robot is and where the obstacle started."""
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.config.max_steps, policy, break_when_any_done=False)
    pos = rollout["next", "state", "robot_pos"]  # [B, T, N, 2]
    obstacles = rollout["next", "state", "obstacle_pos"]  # [B, T, M, 2]
    target = rollout["next", "state", "target_pos"]  # [B, T, 2]
    contact = pairwise_distances(pos, obstacles) < env.config.rho_o  # [B, T, N, M]
    waiting = (torch.linalg.vector_norm(pos - target.unsqueeze(-2), dim=-1) <= env.config.goal_radius)
    waiting = waiting.unsqueeze(-1).expand_as(contact)
    start_gap = torch.linalg.vector_norm(obstacles[:, 0] - target[:, 0].unsqueeze(-2), dim=-1)  # [B, M]
    near_target = (start_gap < near)[:, None, None, :].expand_as(contact)
    first = contact & ~torch.cat([torch.zeros_like(contact[:, :1]), contact[:, :-1]], dim=1)
    speed = torch.linalg.vector_norm(rollout["next", "state", "robot_vel"], dim=-1).unsqueeze(-1).expand_as(contact)
    episodes = contact.shape[0]

    def per_episode(mask: torch.Tensor) -> float:
        return (contact & mask).sum().item() / episodes

    everywhere = torch.ones_like(contact)
    return {
        "ccbro": per_episode(everywhere),
        "waiting": per_episode(waiting),
        "transit": per_episode(~waiting),
        "near_target": per_episode(near_target),
        "elsewhere": per_episode(~near_target),
        "contacts_per_episode": first.sum().item() / episodes,
        "speed_at_contact": speed[first].median().item() if first.any() else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+", metavar="LABEL=CHECKPOINT")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=2024, help="validation episodes by default, not the test seed")
    parser.add_argument("--near", type=float, default=0.2, help="an obstacle this close to the target is 'near'")
    parser.add_argument("--out", type=Path, required=True, help="JSON path")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    labelled = split_labels(parser, args.policies)
    rows: dict[str, dict[str, float]] = {}
    for label, policy, env in policies_on_episodes(labelled, args.episodes, args.seed):
        rows[label] = contact_split(policy, env, args.near)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"scenario": env.config.scenario, "episodes": args.episodes, "seed": args.seed,
                                    "near": args.near, "policies": args.policies, "rows": rows}, indent=1))
    print(f"{'policy':>14} | CCBRO | waiting | transit | near target | elsewhere | contacts | speed at contact")
    for label, r in rows.items():
        print(f"{label:>14} | {r['ccbro']:5.2f} | {r['waiting']:7.2f} | {r['transit']:7.2f} | "
              f"{r['near_target']:11.2f} | {r['elsewhere']:9.2f} | {r['contacts_per_episode']:8.2f} | "
              f"{r['speed_at_contact']:.2f} m/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
