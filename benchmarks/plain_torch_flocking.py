"""Plain-torch flocking simulators: the references that ``bench_env.py`` times FlockingEnv against.

Both compute exactly what one ``FlockingEnv`` step computes (eq. (1) with the acceleration and speed clips,
the wall clamp, obstacle motion, pairwise distances, the communication graph, shared perception with
seen flags, the observation, the five reward terms of eq. (13)-(17) and their weighted sum, truncation
after ``max_steps`` and the reset of finished envs), with no TorchRL and no TensorDict, and hand back the
same public tensors (``[B, N, obs_dim]`` observation, ``[B, N, 1]`` reward and terms, ``[B, K, 2]`` state):

* :class:`PlainTorchFlocking`: the straightforward code a researcher would write, every tensor in the
  natural ``[B, N, 2]`` layout. On CPU its broadcasts over a size-2 innermost axis are slow.
* :class:`PlainTorchFlockingEnvLast`: the same code with the state kept env-last, ``[K, 2, B]``, so that
  every broadcast runs over contiguous env columns (the layout FlockingEnv uses internally): the tuned
  plain-torch floor.

They read their constants from :class:`flock_torchrl.envs.FlockingConfig` so that all simulators agree on
them; nothing else from ``flock_torchrl`` is used.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from flock_torchrl.envs.config import FlockingConfig

# Paper §V.A start positions for three robots (FlockingEnv uses the same).
PAPER_START_N3 = ((-0.7, 0.7), (-0.7, 0.9), (-0.9, 0.7))
TERMS = ("goal", "separation", "cohesion", "obstacle", "smooth", "consensus", "wall", "speed")


@dataclass
class StepOutput:
    """What one step (or reset) hands back: the public tensors of a FlockingEnv step, as plain tensors."""

    observation: torch.Tensor  # [B, N, obs_dim]
    reward: torch.Tensor | None  # [B, N, 1]; None after a reset
    terms: dict[str, torch.Tensor]  # the five unweighted terms, [B, N, 1] each
    truncated: torch.Tensor  # [B, 1] bool
    state: dict[str, torch.Tensor]  # robot_pos, robot_vel, obstacle_pos, obstacle_vel [B, K, 2]; target_pos [B, 2]


class _Episodes:
    """Episode draws shared by both layouts: the target and the obstacles, in ``[count, M, 2]`` layout."""

    def __init__(self, num_envs: int, config: FlockingConfig, seed: int, device: str | torch.device) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.cfg = config.validate()
        self.b, self.n, self.m = num_envs, config.n_robots, config.num_obstacles
        if self.n != 3:
            raise ValueError(f"the reference implements the paper's 3-robot start only, got n_robots={self.n}")
        self.device = torch.device(device)
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(seed)
        self.starts = torch.tensor(PAPER_START_N3, device=self.device)  # [N, 2]
        self.not_self = ~torch.eye(self.n, dtype=torch.bool, device=self.device)  # [N, N]

    def draw(self, count: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Targets ``[count, 2]``, obstacle positions and velocities ``[count, M, 2]`` (rejection-sampled)."""
        cfg, half, dev = self.cfg, self.cfg.arena_half_size, self.device
        targets = cfg.target_low + (cfg.target_high - cfg.target_low) * torch.rand(count, 2, generator=self.gen,
                                                                                  device=dev)
        pos = torch.empty(count, self.m, 2, device=dev)
        pending = torch.ones(count, self.m, dtype=torch.bool, device=dev)
        while True:  # redraw the obstacles too close to a start or the target, all envs at once
            cand = (torch.rand(count, self.m, 2, generator=self.gen, device=dev) * 2 - 1) * half
            pos = torch.where(pending.unsqueeze(-1), cand, pos)
            to_starts = (pos.unsqueeze(2) - self.starts).norm(dim=-1).amin(-1)
            to_target = (pos - targets.unsqueeze(1)).norm(dim=-1)
            pending = (to_starts < cfg.spawn_clearance) | (to_target < cfg.spawn_clearance)
            if not pending.any():
                break
        if cfg.dynamic_obstacles:
            vel = (torch.rand(count, self.m, 2, generator=self.gen, device=dev) * 2 - 1) * cfg.obstacle_max_speed
        else:
            vel = torch.zeros_like(pos)
        return targets, pos, vel

    def reset_indices(self, mask: torch.Tensor | None) -> torch.Tensor:
        if mask is None:
            return torch.arange(self.b, device=self.device)
        return mask.reshape(-1).nonzero().squeeze(-1)

    def step_and_maybe_reset(self, action: torch.Tensor) -> tuple[StepOutput, StepOutput]:
        """A step, then a reset of the finished envs: what a training loop does (cf. TorchRL's method)."""
        out = self.step(action)
        if out.truncated.any():
            return out, self.reset(out.truncated)
        return out, out


class PlainTorchFlocking(_Episodes):
    """Batched flocking in plain torch, natural ``[B, N, 2]`` layout.

    Args:
        num_envs: batch size B.
        config: the task constants (the same dataclass FlockingEnv uses).
        seed: seed of the simulator's own generator.
        device: torch device.

    Examples:
        >>> from flock_torchrl.envs import FlockingConfig
        >>> sim = PlainTorchFlocking(4, FlockingConfig(scenario="static"), seed=0)
        >>> sim.reset().observation.shape
        torch.Size([4, 3, 39])
        >>> sim.step(torch.zeros(4, 3, 2)).reward.shape
        torch.Size([4, 3, 1])
    """

    def __init__(self, num_envs: int, config: FlockingConfig, seed: int = 0, device: str | torch.device = "cpu"):
        super().__init__(num_envs, config, seed, device)
        b, n, m, dev = self.b, self.n, self.m, self.device
        self.pos, self.vel = torch.zeros(b, n, 2, device=dev), torch.zeros(b, n, 2, device=dev)
        self.obs_pos, self.obs_vel = torch.zeros(b, m, 2, device=dev), torch.zeros(b, m, 2, device=dev)
        self.target = torch.zeros(b, 2, device=dev)
        self.steps = torch.zeros(b, 1, dtype=torch.long, device=dev)
        # (i, j) pairs with j != i, grouped by i, j increasing: the "other robots" of the observation.
        self.row = torch.arange(n, device=dev).unsqueeze(-1)
        self.others = torch.arange(n, device=dev).expand(n, -1)[self.not_self].reshape(n, n - 1)

    def reset(self, mask: torch.Tensor | None = None) -> StepOutput:
        """Starts new episodes in the envs where ``mask`` ([B] or [B, 1] bool) is set (all if None)."""
        idx = self.reset_indices(mask)
        if idx.numel():
            targets, obs_pos, obs_vel = self.draw(idx.numel())
            # Out of place, so tensors handed out earlier keep their values.
            self.pos, self.vel, self.target = self.pos.clone(), self.vel.clone(), self.target.clone()
            self.obs_pos, self.obs_vel, self.steps = self.obs_pos.clone(), self.obs_vel.clone(), self.steps.clone()
            self.pos[idx], self.vel[idx], self.target[idx] = self.starts, 0.0, targets
            self.obs_pos[idx], self.obs_vel[idx], self.steps[idx] = obs_pos, obs_vel, 0
        zeros = torch.zeros(self.b, self.n, 1, device=self.device)
        truncated = torch.zeros(self.b, 1, dtype=torch.bool, device=self.device)
        return self._output(self._geometry(), None, {k: zeros.clone() for k in TERMS}, truncated)

    @staticmethod
    def _clip_norm(v: torch.Tensor, max_norm: float) -> torch.Tensor:
        norm = v.norm(dim=-1, keepdim=True)
        return v * (max_norm / norm.clamp_min(torch.finfo(v.dtype).tiny)).clamp_max(1.0)

    def step(self, action: torch.Tensor) -> StepOutput:
        """One step of every env with forces ``action`` ``[B, N, 2]``."""
        cfg, half, r = self.cfg, self.cfg.arena_half_size, self.cfg.reward
        # eq. (1), explicit Euler: the position moves with the old velocity.
        accel = self._clip_norm(action / cfg.robot_mass, cfg.max_accel)
        vel_before = self.vel
        vel = self._clip_norm(vel_before + accel * cfg.dt, cfg.max_speed)
        pos = self.pos + vel_before * cfg.dt
        unconfined = vel
        if cfg.wall_zero_velocity:
            vel = vel.masked_fill((pos.abs() > half) & (pos * vel > 0), 0.0)
        self.pos, self.vel = pos.clamp(-half, half), vel
        if cfg.dynamic_obstacles and self.m:
            op = self.obs_pos + self.obs_vel * cfg.dt
            out = op.abs() > half
            self.obs_pos = torch.where(out, torch.sign(op) * (2 * half) - op, op)
            self.obs_vel = torch.where(out, -self.obs_vel, self.obs_vel)
        self.steps = self.steps + 1

        # Rewards on the state after the step, eq. (13)-(17).
        geo = self._geometry()
        d_rr, d_ro, d_t = geo["d_rr"], geo["d_ro"], geo["d_t"]
        rho_n, rho_c, rho_o = cfg.penalty_thresholds  # rho's shifted by the reward margins (0: eq. 14-16)
        goal = torch.where(d_t <= cfg.rho_g, r.r_goal, -d_t)
        sep = torch.where(d_rr >= rho_n, r.r_avoid, d_rr - rho_n) - r.collision_cost * (d_rr < cfg.rho_n).float()
        sep = sep.masked_fill(~self.not_self, 0).sum(-1)
        excess = d_rr - rho_c if r.cohesion_cap is None else (d_rr - rho_c).clamp_max(r.cohesion_cap)
        coh = torch.where(d_rr <= rho_c, r.r_comm, -excess).masked_fill(~self.not_self, 0).sum(-1)
        d_pen = d_ro
        if r.obstacle_lookahead > 0:  # closest approach within the horizon at the current relative velocity
            rel = geo["obs_rel_pos"]
            u = self.obs_vel.unsqueeze(1) - self.vel.unsqueeze(2)  # [B, N, M, 2]
            t_star = (-(rel * u).sum(-1) / (u * u).sum(-1).clamp_min(1e-12)).clamp(0.0, r.obstacle_lookahead)
            d_pen = (rel + t_star.unsqueeze(-1) * u).norm(dim=-1)
        obst = torch.where(d_pen >= rho_o, r.r_obstacle, d_pen - rho_o) - r.obstacle_collision_cost * (d_ro < cfg.rho_o).float()
        obst = obst.sum(-1)
        s0, s1 = vel_before.norm(dim=-1), self.vel.norm(dim=-1)
        moving = (s0 >= cfg.smooth_min_speed) & (s1 >= cfg.smooth_min_speed)
        cos = ((vel_before * self.vel).sum(-1) / torch.where(moving, s0 * s1, 1.0)).clamp(-1.0, 1.0)
        smooth = torch.where(moving, -torch.arccos(cos), 0.0)
        rel_vel = (self.vel.unsqueeze(1) - self.vel.unsqueeze(2)).norm(dim=-1)  # [B, i, j]
        consensus = -rel_vel.masked_fill(~self.not_self, 0).sum(-1)
        reward = (r.w_goal * goal + r.w_separation * sep + r.w_cohesion * coh + r.w_obstacle * obst
                  + r.w_smooth * smooth + r.w_consensus * consensus)
        wall = -(unconfined - vel).norm(dim=-1)
        speed = -(s1 - r.speed_limit).clamp_min(0.0)
        reward = reward + r.w_wall * wall + r.w_speed * speed
        terms = dict(zip(TERMS, (t.unsqueeze(-1) for t in (goal, sep, coh, obst, smooth, consensus, wall, speed))))
        return self._output(geo, reward.unsqueeze(-1), terms, self.steps >= cfg.max_steps)

    def _geometry(self) -> dict[str, torch.Tensor]:
        rel_pos = self.pos.unsqueeze(1) - self.pos.unsqueeze(2)  # [B, i, j, 2] = p_j - p_i
        obs_rel_pos = self.obs_pos.unsqueeze(1) - self.pos.unsqueeze(2)  # [B, i, k, 2]
        target_off = self.target.unsqueeze(1) - self.pos  # [B, N, 2]
        return {"rel_pos": rel_pos, "obs_rel_pos": obs_rel_pos, "target_off": target_off,
                "d_rr": rel_pos.norm(dim=-1), "d_ro": obs_rel_pos.norm(dim=-1), "d_t": target_off.norm(dim=-1)}

    def _output(self, geo: dict[str, torch.Tensor], reward, terms, truncated) -> StepOutput:
        cfg, b, n = self.cfg, self.b, self.n
        # Shared perception (Fig. 2): i sees k if i or one of its communication neighbours is within ρ_p.
        adjacency = (geo["d_rr"] <= cfg.rho_c) & self.not_self  # [B, N, N]
        direct = geo["d_ro"] <= cfg.rho_p  # [B, N, M]
        relayed = (adjacency.unsqueeze(-1) & direct.unsqueeze(1)).any(2)
        seen = (direct | relayed).unsqueeze(-1).to(self.pos.dtype)  # [B, N, M, 1]
        rel_vel = self.vel.unsqueeze(1) - self.vel.unsqueeze(2)
        obs_rel_vel = self.obs_vel.unsqueeze(1) - self.vel.unsqueeze(2)
        other_pos = geo["rel_pos"][:, self.row, self.others]  # [B, N, N-1, 2]
        other_vel = rel_vel[:, self.row, self.others]
        obstacle_block = torch.cat([geo["obs_rel_pos"] * seen, obs_rel_vel * seen, seen], dim=-1)  # [B, N, M, 5]
        if cfg.obstacle_order == "nearest":  # perceived obstacles nearest first, the others last
            key = torch.where(seen.squeeze(-1) > 0, geo["d_ro"], torch.full_like(geo["d_ro"], float("inf")))
            order = key.argsort(dim=2, stable=True).unsqueeze(-1).expand_as(obstacle_block)
            obstacle_block = obstacle_block.gather(2, order)
        observation = torch.cat(
            [self.pos, self.vel, geo["target_off"], other_pos.reshape(b, n, -1), other_vel.reshape(b, n, -1),
             obstacle_block.reshape(b, n, -1)],
            dim=-1,
        )
        state = {"robot_pos": self.pos, "robot_vel": self.vel, "obstacle_pos": self.obs_pos,
                 "obstacle_vel": self.obs_vel, "target_pos": self.target}
        return StepOutput(observation, reward, terms, truncated, state)


class PlainTorchFlockingEnvLast(_Episodes):
    """The same simulator with env-last state ``[K, 2, B]``; outputs in the public ``[B, ...]`` layout.

    Args and examples as :class:`PlainTorchFlocking`; ``step`` takes the action as ``[B, N, 2]``.

    Examples:
        >>> from flock_torchrl.envs import FlockingConfig
        >>> sim = PlainTorchFlockingEnvLast(4, FlockingConfig(scenario="static"), seed=0)
        >>> sim.step(torch.zeros(4, 3, 2)).observation.shape
        torch.Size([4, 3, 39])
    """

    def __init__(self, num_envs: int, config: FlockingConfig, seed: int = 0, device: str | torch.device = "cpu"):
        super().__init__(num_envs, config, seed, device)
        b, n, m, dev = self.b, self.n, self.m, self.device
        self.pos, self.vel = torch.zeros(n, 2, b, device=dev), torch.zeros(n, 2, b, device=dev)
        self.obs_pos, self.obs_vel = torch.zeros(m, 2, b, device=dev), torch.zeros(m, 2, b, device=dev)
        self.target = torch.zeros(1, 2, b, device=dev)
        self.steps = torch.zeros(b, 1, dtype=torch.long, device=dev)
        self.pair_mask = self.not_self.to(torch.get_default_dtype()).unsqueeze(-1)  # [N, N, 1]
        self.others = torch.arange(n * n, device=dev).reshape(n, n)[self.not_self]  # flat i*N+j, j != i

    def set_public_state(self, state: dict[str, torch.Tensor], steps: torch.Tensor) -> None:
        """Loads ``[B, K, 2]`` state (e.g. FlockingEnv's ``td["state"]``) into the env-last buffers."""
        def env_last(t: torch.Tensor) -> torch.Tensor:
            return t.permute(1, 2, 0).contiguous()

        self.pos, self.vel = env_last(state["robot_pos"]), env_last(state["robot_vel"])
        self.obs_pos, self.obs_vel = env_last(state["obstacle_pos"]), env_last(state["obstacle_vel"])
        self.target, self.steps = state["target_pos"].T.unsqueeze(0).contiguous(), steps.clone()

    def reset(self, mask: torch.Tensor | None = None) -> StepOutput:
        """Starts new episodes in the envs where ``mask`` ([B] or [B, 1] bool) is set (all if None)."""
        idx = self.reset_indices(mask)
        if idx.numel():
            targets, obs_pos, obs_vel = self.draw(idx.numel())
            self.pos, self.vel, self.target = self.pos.clone(), self.vel.clone(), self.target.clone()
            self.obs_pos, self.obs_vel, self.steps = self.obs_pos.clone(), self.obs_vel.clone(), self.steps.clone()
            self.pos[..., idx], self.vel[..., idx] = self.starts.unsqueeze(-1), 0.0
            self.target[..., idx] = targets.T.unsqueeze(0)
            self.obs_pos[..., idx], self.obs_vel[..., idx] = obs_pos.permute(1, 2, 0), obs_vel.permute(1, 2, 0)
            self.steps[idx] = 0
        zeros = torch.zeros(self.b, self.n, 1, device=self.device)
        truncated = torch.zeros(self.b, 1, dtype=torch.bool, device=self.device)
        return self._output(self._geometry(), None, {k: zeros.clone() for k in TERMS}, truncated)

    @staticmethod
    def _norm(v: torch.Tensor) -> torch.Tensor:
        return torch.hypot(v[..., 0, :], v[..., 1, :])

    def _clip_norm(self, v: torch.Tensor, max_norm: float) -> torch.Tensor:
        norm = self._norm(v).unsqueeze(-2)
        return v * (max_norm / norm.clamp_min(torch.finfo(v.dtype).tiny)).clamp_max(1.0)

    def step(self, action: torch.Tensor) -> StepOutput:
        """One step of every env with forces ``action`` ``[B, N, 2]``."""
        cfg, half, r = self.cfg, self.cfg.arena_half_size, self.cfg.reward
        accel = self._clip_norm(action.permute(1, 2, 0) / cfg.robot_mass, cfg.max_accel)
        vel_before = self.vel
        vel = self._clip_norm(vel_before + accel * cfg.dt, cfg.max_speed)
        pos = self.pos + vel_before * cfg.dt
        unconfined = vel
        if cfg.wall_zero_velocity:
            vel = vel.masked_fill((pos.abs() > half) & (pos * vel > 0), 0.0)
        self.pos, self.vel = pos.clamp(-half, half), vel
        if cfg.dynamic_obstacles and self.m:
            op = self.obs_pos + self.obs_vel * cfg.dt
            out = op.abs() > half
            self.obs_pos = torch.where(out, torch.sign(op) * (2 * half) - op, op)
            self.obs_vel = torch.where(out, -self.obs_vel, self.obs_vel)
        self.steps = self.steps + 1

        geo = self._geometry()
        d_rr, d_ro, d_t = geo["d_rr"], geo["d_ro"], geo["d_t"]  # [N, N, B], [N, M, B], [N, B]
        rho_n, rho_c, rho_o = cfg.penalty_thresholds
        goal = torch.where(d_t <= cfg.rho_g, r.r_goal, -d_t)
        sep = torch.where(d_rr >= rho_n, r.r_avoid, d_rr - rho_n) - r.collision_cost * (d_rr < cfg.rho_n).float()
        sep = (sep * self.pair_mask).sum(1)
        excess = d_rr - rho_c if r.cohesion_cap is None else (d_rr - rho_c).clamp_max(r.cohesion_cap)
        coh = (torch.where(d_rr <= rho_c, r.r_comm, -excess) * self.pair_mask).sum(1)
        d_pen = d_ro
        if r.obstacle_lookahead > 0:
            rel = geo["obs_rel_pos"]  # [N, M, 2, B]
            u = self.obs_vel.unsqueeze(0) - self.vel.unsqueeze(1)
            t_star = (-(rel * u).sum(-2) / (u * u).sum(-2).clamp_min(1e-12)).clamp(0.0, r.obstacle_lookahead)
            d_pen = self._norm(rel + t_star.unsqueeze(-2) * u)
        obst = torch.where(d_pen >= rho_o, r.r_obstacle, d_pen - rho_o) - r.obstacle_collision_cost * (d_ro < cfg.rho_o).float()
        obst = obst.sum(1)
        s0, s1 = self._norm(vel_before), self._norm(self.vel)
        moving = (s0 >= cfg.smooth_min_speed) & (s1 >= cfg.smooth_min_speed)
        cos = ((vel_before * self.vel).sum(-2) / torch.where(moving, s0 * s1, 1.0)).clamp(-1.0, 1.0)
        smooth = torch.where(moving, -torch.arccos(cos), 0.0)
        consensus = -(self._norm(self.vel.unsqueeze(0) - self.vel.unsqueeze(1)) * self.pair_mask).sum(1)
        reward = (r.w_goal * goal + r.w_separation * sep + r.w_cohesion * coh + r.w_obstacle * obst
                  + r.w_smooth * smooth + r.w_consensus * consensus)
        wall = -self._norm(unconfined - vel)
        speed = -(s1 - r.speed_limit).clamp_min(0.0)
        reward = reward + r.w_wall * wall + r.w_speed * speed
        terms = dict(zip(TERMS, (t.T.unsqueeze(-1) for t in (goal, sep, coh, obst, smooth, consensus, wall, speed))))
        return self._output(geo, reward.T.unsqueeze(-1), terms, self.steps >= cfg.max_steps)

    def _geometry(self) -> dict[str, torch.Tensor]:
        rel_pos = self.pos.unsqueeze(0) - self.pos.unsqueeze(1)  # [i, j, 2, B] = p_j - p_i
        obs_rel_pos = self.obs_pos.unsqueeze(0) - self.pos.unsqueeze(1)  # [i, k, 2, B]
        target_off = self.target - self.pos  # [N, 2, B]
        return {"rel_pos": rel_pos, "obs_rel_pos": obs_rel_pos, "target_off": target_off,
                "d_rr": self._norm(rel_pos), "d_ro": self._norm(obs_rel_pos), "d_t": self._norm(target_off)}

    def _output(self, geo: dict[str, torch.Tensor], reward, terms, truncated) -> StepOutput:
        cfg, b, n = self.cfg, self.b, self.n
        adjacency = (geo["d_rr"] <= cfg.rho_c) & self.not_self.unsqueeze(-1)  # [N, N, B]
        direct = geo["d_ro"] <= cfg.rho_p  # [N, M, B]
        relayed = (adjacency.unsqueeze(2) & direct.unsqueeze(0)).any(1)
        seen = (direct | relayed).to(self.pos.dtype).unsqueeze(2)  # [N, M, 1, B]
        rel_vel = self.vel.unsqueeze(0) - self.vel.unsqueeze(1)
        obs_rel_vel = self.obs_vel.unsqueeze(0) - self.vel.unsqueeze(1)
        other_pos = geo["rel_pos"].reshape(n * n, 2, b).index_select(0, self.others).reshape(n, -1, b)
        other_vel = rel_vel.reshape(n * n, 2, b).index_select(0, self.others).reshape(n, -1, b)
        obstacle_block = torch.cat([geo["obs_rel_pos"] * seen, obs_rel_vel * seen, seen], dim=2)  # [N, M, 5, B]
        if cfg.obstacle_order == "nearest":
            key = torch.where(seen.squeeze(2) > 0, geo["d_ro"], torch.full_like(geo["d_ro"], float("inf")))
            order = key.argsort(dim=1, stable=True).unsqueeze(2).expand_as(obstacle_block)
            obstacle_block = obstacle_block.gather(1, order)
        features = torch.cat([self.pos, self.vel, geo["target_off"], other_pos, other_vel,
                              obstacle_block.reshape(n, -1, b)], dim=1)  # [N, F, B]
        observation = features.reshape(-1, b).T.contiguous().reshape(b, n, -1)
        state = {"robot_pos": _public(self.pos), "robot_vel": _public(self.vel), "obstacle_pos": _public(self.obs_pos),
                 "obstacle_vel": _public(self.obs_vel), "target_pos": _public(self.target).squeeze(1)}
        return StepOutput(observation, reward, terms, truncated, state)


def _public(env_last: torch.Tensor) -> torch.Tensor:
    """``[K, 2, B]`` -> contiguous ``[B, K, 2]``."""
    k, _, b = env_last.shape
    return env_last.reshape(2 * k, b).T.contiguous().reshape(b, k, 2)
