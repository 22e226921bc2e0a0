"""PER-MADDPG in bare torch: the reference that ``train_throughput.py`` times ``MADDPGTrainer`` against.

The same work as one training run of flock_torchrl, with no TorchRL and no TensorDict: the plain-torch
simulator (``PlainTorchFlockingEnvLast``), a preallocated ring buffer of plain tensors holding the same
transition fields, a plain rank-based sampler (priorities re-argsorted every ``rerank_every`` priority
updates, newer transitions ranked on top with the maximum priority, ranks drawn by inverting the cached
power-law CDF with ``torch.searchsorted``, IS weights normalized by the batch maximum), per-agent
``nn.Sequential`` MLPs with per-agent Adam, and Algorithm 1's order per agent: sample, TD target with the
target actors and critic, weighted critic loss, priority update with ``|δ|``, critic step, actor step (only
``a_i`` replaced by ``μ_i(o_i)``); then soft target updates with ``torch._foreach_lerp_``.

It mirrors the trainer's loop interface (``collect_step``, ``updates_due``, ``update_round``, ``evaluate``,
``save``, ``counters``, ``timer``, ``len(buffer)``) so that the benchmark drives both the same way.
"""
from __future__ import annotations

import contextlib
import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ContextManager

import torch
from torch import nn
from torch.nn import functional as F

from plain_torch_flocking import TERMS, PlainTorchFlockingEnvLast

FIELDS = ("obs", "act", "next_obs", "rew", "term", "trunc", "done")


@dataclass
class BareConfig:
    """Everything the reference reads (the benchmark fills it from the composed Hydra config)."""

    num_envs: int = 100
    eval_episodes: int = 100
    eval_seed: int = 123
    seed: int = 0
    capacity: int = 1_000_000
    batch_size: int = 1024
    learning_starts: int = 61_440
    update_every: int = 100
    total_rounds: int = 35_385  # for the beta schedule
    gamma: float = 0.95
    tau: float = 0.01
    lr: float = 0.01
    max_grad_norm: float = 0.5
    actor_regularization: float = 1e-3
    hidden: int = 64
    prioritized: bool = True
    sample_per_agent: bool = True
    alpha: float = 0.7
    beta: float = 0.5
    beta_final: float = 1.0
    eps: float = 1e-6
    rerank_every: int = 100
    sigma_init: float = 1.0
    sigma_end: float = 0.05
    anneal_transitions: int = 2_880_000
    fused_adam: bool = False
    device: str = "cpu"


@dataclass
class Counters:
    transitions: int = 0
    episodes: int = 0
    update_rounds: int = 0
    updates_due_at: int = 0


class RingBuffer:
    """Preallocated plain tensors, written at a cursor that wraps around.

    Examples:
        >>> buffer = RingBuffer(1000, n=3, obs_dim=39, act_dim=2, device="cpu")
        >>> len(buffer), buffer.data["obs"].shape
        (0, torch.Size([1000, 3, 39]))
    """

    def __init__(self, capacity: int, n: int, obs_dim: int, act_dim: int, device: str) -> None:
        shapes = {"obs": (n, obs_dim), "act": (n, act_dim), "next_obs": (n, obs_dim), "rew": (n, 1)}
        self.data = {k: torch.zeros(capacity, *s, device=device) for k, s in shapes.items()}
        flags = ("term", "trunc", "done")
        self.data.update({k: torch.zeros(capacity, 1, dtype=torch.bool, device=device) for k in flags})
        self.capacity, self.cursor, self.size = capacity, 0, 0

    def __len__(self) -> int:
        return self.size

    def extend(self, values: dict[str, torch.Tensor]) -> torch.Tensor:
        count = values["obs"].shape[0]
        slots = (self.cursor + torch.arange(count, device=values["obs"].device)) % self.capacity
        for key in FIELDS:
            self.data[key].index_copy_(0, slots, values[key])
        self.cursor, self.size = (self.cursor + count) % self.capacity, min(self.size + count, self.capacity)
        return slots

    def gather(self, slots: torch.Tensor) -> dict[str, torch.Tensor]:
        return {key: self.data[key].index_select(0, slots) for key in FIELDS}


class RankSampler:
    """Rank-based PER: P(rank r) ∝ r^-α over the S filled slots, rank 1 = largest |δ|.

    Examples:
        >>> sampler = RankSampler(BareConfig(capacity=100))
        >>> sampler.add(torch.arange(100))
        >>> slots, weight = sampler.sample(100, 32)
        >>> slots.shape, float(weight.max())
        (torch.Size([32]), 1.0)
    """

    def __init__(self, cfg: BareConfig) -> None:
        self.cfg, dev = cfg, cfg.device
        self.priority = torch.zeros(cfg.capacity, device=dev)
        self.max_priority = torch.ones((), device=dev)
        self.cdf = torch.arange(1, cfg.capacity + 1, dtype=torch.float64, device=dev).pow(-cfg.alpha).cumsum(0)
        self.order = torch.zeros(0, dtype=torch.long, device=dev)  # slots by descending priority at the last sort
        self.recent: list[torch.Tensor] = []  # slots written since then (max priority: ranked on top)
        self.updates, self.beta = 0, cfg.beta

    def add(self, slots: torch.Tensor) -> None:
        self.priority[slots] = self.max_priority
        self.recent.append(slots.flip(0))

    def sample(self, size: int, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        dev = self.cfg.device
        if not self.cfg.prioritized:
            return torch.randint(size, (k,), device=dev), torch.ones(k, device=dev)
        if len(self.recent) > 1:
            self.recent = [torch.cat(self.recent[::-1])]  # newest first
        recent = self.recent[0] if self.recent else self.order[:0]
        u = torch.arange(k, dtype=torch.float64, device=dev) + torch.rand(k, dtype=torch.float64, device=dev)
        u = u / k * self.cdf[size - 1]  # stratified: one uniform per 1/k of the mass
        ranks = torch.searchsorted(self.cdf[:size], u).clamp_(max=size - 1)
        n_new, n_old = recent.numel(), self.order.numel()
        from_new = recent[ranks.clamp(max=n_new - 1)] if n_new else ranks
        from_old = self.order[(ranks - n_new).clamp(0, n_old - 1)] if n_old else ranks
        slots = torch.where(ranks < n_new, from_new, from_old)
        prob = (ranks + 1).double().pow(-self.cfg.alpha) / self.cdf[size - 1]
        weight = (size * prob).pow(-self.beta)
        return slots, (weight / weight.max()).float()

    def update(self, slots: torch.Tensor, abs_td: torch.Tensor, size: int) -> None:
        self.priority[slots] = abs_td + self.cfg.eps
        self.max_priority = torch.maximum(self.max_priority, abs_td.max())
        self.updates += 1
        if self.updates % self.cfg.rerank_every == 0:
            self.order = torch.argsort(self.priority[:size], descending=True)
            self.recent = []


def mlp(inputs: int, outputs: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, outputs))


def detached_forward(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``net(x)`` with detached weights: the actor loss's gradient reaches the actions only."""
    for layer in net:
        x = F.linear(x, layer.weight.detach(), layer.bias.detach()) if isinstance(layer, nn.Linear) else layer(x)
    return x


@dataclass
class BareMADDPGTrainer:
    """Collection, Algorithm 1 update rounds, evaluation and checkpoints in plain torch.

    Examples:
        >>> import tempfile
        >>> from flock_torchrl.envs import FlockingConfig
        >>> cfg = BareConfig(num_envs=8, eval_episodes=2, capacity=256, batch_size=16, learning_starts=64)
        >>> trainer = BareMADDPGTrainer(cfg, FlockingConfig(scenario="static"), Path(tempfile.mkdtemp()))
        >>> while not trainer.updates_due():
        ...     _ = trainer.collect_step()
        >>> trainer.update_round()
        >>> trainer.counters.update_rounds
        1
    """

    cfg: BareConfig
    env_config: object  # flock_torchrl.envs.FlockingConfig: the simulator's constants
    run_dir: Path
    timer: Callable[[str], ContextManager] = field(default=lambda phase: contextlib.nullcontext())

    def __post_init__(self) -> None:
        cfg = self.cfg
        torch.manual_seed(cfg.seed)
        self.env = PlainTorchFlockingEnvLast(cfg.num_envs, self.env_config, seed=cfg.seed, device=cfg.device)
        self.eval_env = PlainTorchFlockingEnvLast(cfg.eval_episodes, self.env_config, seed=cfg.eval_seed,
                                                  device=cfg.device)
        self.obs = self.env.reset().observation
        self.n, obs_dim = self.obs.shape[1:]
        self.max_force = self.env_config.max_force
        self.buffer = RingBuffer(cfg.capacity, self.n, obs_dim, 2, cfg.device)
        self.sampler = RankSampler(cfg)
        self.actors = nn.ModuleList(mlp(obs_dim, 2, cfg.hidden) for _ in range(self.n)).to(cfg.device)
        self.critics = nn.ModuleList(mlp(self.n * (obs_dim + 2), 1, cfg.hidden) for _ in range(self.n)).to(cfg.device)
        self.target_actors, self.target_critics = copy.deepcopy(self.actors), copy.deepcopy(self.critics)
        adam = {"lr": cfg.lr, **({"fused": True} if cfg.fused_adam else {})}
        self.actor_opts = [torch.optim.Adam(a.parameters(), **adam) for a in self.actors]
        self.critic_opts = [torch.optim.Adam(c.parameters(), **adam) for c in self.critics]
        self.sources = [*self.actors.parameters(), *self.critics.parameters()]
        self.targets = [*self.target_actors.parameters(), *self.target_critics.parameters()]
        self.counters = Counters(updates_due_at=cfg.learning_starts)
        self.episode_sums = torch.zeros(cfg.num_envs, 1 + len(TERMS), device=cfg.device)  # return and the terms

    def act(self, obs: torch.Tensor, actors: nn.ModuleList) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions ``max_force * tanh(param)`` of every agent and their pre-activations, ``[B, N, 2]``."""
        param = torch.stack([actors[j](obs[:, j]) for j in range(self.n)], 1)
        return self.max_force * torch.tanh(param), param

    # ------------------------------------------------------------------ collection
    def collect_step(self) -> int:
        cfg, c = self.cfg, self.counters
        with self.timer("env"), torch.no_grad():
            sigma = cfg.sigma_init + (cfg.sigma_end - cfg.sigma_init) * min(c.transitions / cfg.anneal_transitions, 1)
            action = self.act(self.obs, self.actors)[0]
            action = (action + sigma * torch.randn_like(action)).clamp(-self.max_force, self.max_force)
            out, nxt = self.env.step_and_maybe_reset(action)
        with self.timer("replay_write"):
            term = torch.zeros_like(out.truncated)
            slots = self.buffer.extend({"obs": self.obs, "act": action, "next_obs": out.observation, "rew": out.reward,
                                        "term": term, "trunc": out.truncated, "done": out.truncated | term})
            self.sampler.add(slots)
        self.obs = nxt.observation
        c.transitions += cfg.num_envs
        self.episode_sums += torch.cat([out.reward, *out.terms.values()], -1).mean(1)
        done = out.truncated.squeeze(-1)
        finished = int(done.sum())
        if finished:
            c.episodes += finished
            self.last_episode_means = self.episode_sums[done].mean(0)
            self.episode_sums[done] = 0.0
        return finished

    # ------------------------------------------------------------------ updates
    def updates_due(self) -> bool:
        return self.counters.transitions >= self.counters.updates_due_at and len(self.buffer) >= self.cfg.batch_size

    def update_round(self) -> None:
        cfg, batch = self.cfg, None
        for i in range(self.n):
            if batch is None or cfg.sample_per_agent:
                with self.timer("replay_sample"):
                    slots, weight = self.sampler.sample(len(self.buffer), cfg.batch_size)
                    batch = self.buffer.gather(slots)
            with self.timer("update"):
                critic_loss, abs_td = self.critic_loss(i, batch, weight)
            if cfg.prioritized:
                with self.timer("replay_priority"):
                    self.sampler.update(slots, abs_td, len(self.buffer))
            with self.timer("update"):
                self.step(self.critic_opts[i], self.critics[i], critic_loss)
                self.step(self.actor_opts[i], self.actors[i], self.actor_loss(i, batch))
        with self.timer("update"), torch.no_grad():
            torch._foreach_lerp_(self.targets, self.sources, cfg.tau)
        progress = min(self.counters.update_rounds / max(cfg.total_rounds, 1), 1.0)
        self.sampler.beta = cfg.beta + (cfg.beta_final - cfg.beta) * progress
        self.counters.update_rounds += 1
        self.counters.updates_due_at += cfg.update_every

    def critic_loss(self, i: int, b: dict[str, torch.Tensor], weight: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            next_action = self.act(b["next_obs"], self.target_actors)[0]
            next_q = self.target_critics[i](torch.cat([b["next_obs"], next_action], -1).flatten(1))
            target = b["rew"][:, i] + self.cfg.gamma * next_q.masked_fill(b["term"], 0.0)  # truncation bootstraps
        delta = (self.critics[i](torch.cat([b["obs"], b["act"]], -1).flatten(1)) - target).squeeze(-1)
        return (weight * delta.square()).mean(), delta.detach().abs()

    def actor_loss(self, i: int, b: dict[str, torch.Tensor]) -> torch.Tensor:
        param = self.actors[i](b["obs"][:, i])
        joint = torch.cat([b["act"][:, :i], self.max_force * torch.tanh(param).unsqueeze(1), b["act"][:, i + 1:]], 1)
        q = detached_forward(self.critics[i], torch.cat([b["obs"], joint], -1).flatten(1))
        return -q.mean() + self.cfg.actor_regularization * param.square().mean()

    def step(self, optimizer: torch.optim.Optimizer, net: nn.Module, loss: torch.Tensor) -> None:
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), self.cfg.max_grad_norm)
        optimizer.step()

    # ------------------------------------------------------------------ evaluation and checkpoints
    def evaluate(self, with_figure: bool = False) -> dict[str, float]:
        """Deterministic policy on ``eval_episodes`` fresh episodes; the paper's indices (no figure)."""
        with self.timer("evaluation"), torch.no_grad():
            self.eval_env.gen.manual_seed(self.cfg.eval_seed)
            out, pos, ret = self.eval_env.reset(), [], 0.0
            for _ in range(self.env_config.max_steps):
                out = self.eval_env.step(self.act(out.observation, self.actors)[0])
                pos.append(out.state["robot_pos"])
                ret = ret + out.reward.mean((1, 2))
            pos, ec = torch.stack(pos, 1), self.env_config  # [B, T, N, 2]
            d_rr = torch.cdist(pos, pos)[..., *torch.triu_indices(self.n, self.n, 1)]  # [B, T, pairs]
            d_ro = torch.cdist(pos, out.state["obstacle_pos"].unsqueeze(1).expand(-1, pos.shape[1], -1, -1))
            d_t = (pos - out.state["target_pos"][:, None, None]).norm(dim=-1)
            return {"ccbrr": float((d_rr < ec.rho_n).sum((1, 2)).float().mean()),
                    "ccbro": float((d_ro < ec.rho_o).sum((1, 2, 3)).float().mean()),
                    "mdbrt": float(d_t.mean()), "mdbrr": float(d_rr.mean()),
                    "success": float((d_t[:, -1] <= ec.rho_g).all(-1).float().mean()),
                    "episode_return": float(ret.mean())}

    def save(self) -> Path:
        """``last.pt`` with the filled buffer and sampler, plus a periodic copy without them (atomic, fsync)."""
        with self.timer("checkpoint"):
            size = len(self.buffer)
            weights = {"actors": self.actors.state_dict(), "critics": self.critics.state_dict(),
                       "target_actors": self.target_actors.state_dict(),
                       "target_critics": self.target_critics.state_dict(),
                       "optimizers": [o.state_dict() for o in (*self.actor_opts, *self.critic_opts)]}
            replay = {"data": {k: v[:size].clone() for k, v in self.buffer.data.items()},
                      "priority": self.sampler.priority[:size].clone(), "cursor": self.buffer.cursor}
            directory = self.run_dir / "checkpoints"
            last = _atomic_save({**weights, "replay": replay}, directory / "last.pt")
            _atomic_save(weights, directory / f"episode_{self.counters.episodes:07d}.pt")
            return last


def _atomic_save(payload: dict, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        torch.save(payload, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path
