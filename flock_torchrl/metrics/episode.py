"""The paper's per-episode evaluation indices (§V.B), computed from a rollout tensordict.

Which positions: the state *after* each step, ``("next", "state", ...)``. A rollout of T steps then scores
the T states the policy produced (``p^1 .. p^T``), the same states the step rewards are computed on
(see :mod:`flock_torchrl.envs`), and "the last step" of the success test is the final state ``p^T``. The reset state ``p^0`` is
fixed by the env (the start lattice) and says nothing about the policy, so it is left out.

Which steps: if the rollout carries ``("next", "done")``, only the steps up to and including the first
``done`` of each env count (a rollout longer than one episode scores its first episode); otherwise all T.
"""
from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.metrics.graph import is_connected, pairwise_distances, upper_pairs

__all__ = ["episode_metrics", "METRIC_KEYS"]

NestedKey = str | tuple[str, ...]

METRIC_KEYS = (
    "ccbrr",
    "ccbro",
    "mdbrt",
    "mdbrr",
    "success",
    "connectivity",
    "episode_return",
    "episode_length",
)


def _state(rollout: TensorDictBase, state_key: tuple[str, ...], name: str, required: bool = True) -> torch.Tensor | None:
    key = (*state_key, name)
    value = rollout.get(key, None)
    if value is None and required:
        raise KeyError(f"rollout has no entry {key}; episode_metrics needs the env's true state")
    return value


def _valid_steps(rollout: TensorDictBase, device: torch.device) -> torch.Tensor:
    """``[B, T]`` bool: the steps up to and including each env's first ``done``."""
    b, t = rollout.batch_size
    done = rollout.get(("next", "done"), None)
    if done is None:
        return torch.ones(b, t, dtype=torch.bool, device=device)
    done = done.reshape(b, t).to(device, torch.int64)
    return (done.cumsum(-1) - done) == 0


def _masked_mean(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over the last (time) dim of ``values`` ``[B, T]`` where ``valid``; ``[B]``."""
    weights = valid.to(values.dtype)
    return (values * weights).sum(-1) / weights.sum(-1).clamp_min(1.0)


def episode_metrics(
    rollout_td: TensorDictBase,
    config: FlockingConfig,
    *,
    reduce: bool = True,
    state_key: NestedKey = ("next", "state"),
) -> dict[str, Any]:
    """CCBRR, CCBRO, MDBRT, MDBRR, success, connectivity and return of every episode of a rollout.

    Per episode (one env's row of the rollout), with positions ``p_i^t`` after step ``t`` and target ``g``:

    * ``ccbrr``: Σ_t #{unordered robot pairs with ``‖p_i - p_j‖ < ρ_n``}.
    * ``ccbro``: Σ_t #{(robot, obstacle) pairs with ``‖p_i - o_k‖ < ρ_o``}.
    * ``mdbrt``: mean over steps and robots of ``‖p_i - g‖``.
    * ``mdbrr``: mean over steps and unordered pairs of ``‖p_i - p_j‖`` (0 for a single robot: no pairs).
    * ``success``: 1 if every robot is within ρ_g of ``g`` (``≤``) at the last step, else 0.
    * ``connectivity``: fraction of steps whose communication graph (edges ``‖p_i - p_j‖ ≤ ρ_c``) is connected.
    * ``episode_return``: Σ_t of the mean over robots of ``("next", "agents", "reward")`` (if present).
    * ``episode_length``: number of steps scored.

    Args:
        rollout_td: a rollout with batch ``[B, T]`` (or ``[T]`` for one env), e.g. from
            ``env.rollout(60, policy, break_when_any_done=False)``.
        config: the env's :class:`~flock_torchrl.envs.FlockingConfig` (gives ρ_n, ρ_o, ρ_c, ρ_g).
        reduce: ``True`` (default): a JSON-ready dict of python floats, the means over the B episodes, plus
            ``"episodes"`` (B) and ``"episode_return_per_robot"`` (a list of N floats). ``False``: a dict of
            ``[B]`` tensors (``episode_return_per_robot`` is ``[B, N]``).
        state_key: where the state is read; the default is the state after each step (module docstring).

    Returns:
        The metrics dict described above.

    Examples:
        >>> from flock_torchrl.envs import FlockingEnv
        >>> from flock_torchrl.metrics import episode_metrics
        >>> from flock_torchrl.policies import OlfatiSaberController
        >>> env = FlockingEnv(num_envs=16, scenario="free", seed=0)
        >>> rollout = env.rollout(60, OlfatiSaberController(env.config), break_when_any_done=False)
        >>> metrics = episode_metrics(rollout, env.config)
        >>> sorted(metrics)[:4]
        ['ccbro', 'ccbrr', 'connectivity', 'episode_length']
        >>> episode_metrics(rollout, env.config, reduce=False)["mdbrt"].shape
        torch.Size([16])
    """
    if not isinstance(rollout_td, TensorDictBase):
        raise TypeError(f"rollout_td must be a TensorDict, got {type(rollout_td).__name__}")
    if not isinstance(config, FlockingConfig):
        raise TypeError(f"config must be a FlockingConfig, got {type(config).__name__}")
    if rollout_td.batch_dims == 1:
        rollout_td = rollout_td.unsqueeze(0)
    if rollout_td.batch_dims != 2:
        raise ValueError(f"rollout_td must have batch [B, T] or [T], got {list(rollout_td.batch_size)}")
    if rollout_td.batch_size[1] == 0:
        raise ValueError("rollout_td has no steps (T = 0)")
    state_key = (state_key,) if isinstance(state_key, str) else tuple(state_key)

    robots = _state(rollout_td, state_key, "robot_pos")  # [B, T, N, 2]
    target = _state(rollout_td, state_key, "target_pos")  # [B, T, 2]
    obstacles = _state(rollout_td, state_key, "obstacle_pos", required=False)
    valid = _valid_steps(rollout_td, robots.device)
    b, t, n = robots.shape[:3]
    dtype = robots.dtype if robots.is_floating_point() else torch.float32

    robot_dist = pairwise_distances(robots, robots)  # [B, T, N, N]
    pairs = upper_pairs(n, robots.device)
    pair_dist = robot_dist[..., pairs]  # [B, T, N(N-1)/2]
    collisions_rr = (pair_dist < config.rho_n).sum(-1)
    if obstacles is not None and obstacles.shape[-2] > 0:
        collisions_ro = (pairwise_distances(robots, obstacles) < config.rho_o).flatten(-2).sum(-1)
    else:
        collisions_ro = torch.zeros(b, t, dtype=torch.int64, device=robots.device)
    to_target = torch.linalg.vector_norm(robots - target.unsqueeze(-2), dim=-1)  # [B, T, N]
    mean_pair = pair_dist.mean(-1) if pair_dist.shape[-1] else torch.zeros(b, t, dtype=dtype, device=robots.device)
    connected = is_connected(robot_dist <= config.rho_c)  # [B, T]

    last = valid.sum(-1).clamp_min(1) - 1  # index of the last scored step
    last_dist = to_target.gather(1, last.view(b, 1, 1).expand(b, 1, n)).squeeze(1)
    out: dict[str, torch.Tensor] = {
        "ccbrr": (collisions_rr * valid).sum(-1).to(dtype),
        "ccbro": (collisions_ro * valid).sum(-1).to(dtype),
        "mdbrt": _masked_mean(to_target.mean(-1).to(dtype), valid),
        "mdbrr": _masked_mean(mean_pair.to(dtype), valid),
        "success": (last_dist <= config.goal_radius).all(-1).to(dtype),
        "connectivity": _masked_mean(connected.to(dtype), valid),
        "episode_length": valid.sum(-1).to(dtype),
    }
    reward = rollout_td.get(("next", "agents", "reward"), None)
    if reward is not None:
        per_robot = (reward.reshape(b, t, -1).to(dtype) * valid.unsqueeze(-1)).sum(1)  # [B, N]
        out["episode_return"] = per_robot.mean(-1)
        out["episode_return_per_robot"] = per_robot
    if not reduce:
        return out
    reduced: dict[str, Any] = {
        key: float(value.mean()) for key, value in out.items() if key != "episode_return_per_robot"
    }
    if "episode_return_per_robot" in out:
        reduced["episode_return_per_robot"] = out["episode_return_per_robot"].mean(0).tolist()
    reduced["episodes"] = b
    return reduced
