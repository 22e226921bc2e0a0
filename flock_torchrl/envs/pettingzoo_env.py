"""A PettingZoo ``ParallelEnv`` view of :class:`~flock_torchrl.envs.FlockingEnv` (one arena, same simulator)."""
from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv
from tensordict import TensorDict

from flock_torchrl.envs.flocking import REWARD_TERM_KEYS, FlockingEnv


class FlockingParallelEnv(ParallelEnv):
    """The flocking task as a PettingZoo parallel environment with agents ``robot_0 .. robot_{N-1}``.

    It drives a one-env :class:`FlockingEnv`, so both APIs share every line of the simulation. Episodes end
    by truncation after ``max_steps`` steps; ``infos[agent]`` holds the unweighted reward terms.

    Args:
        scenario: ``"free"``, ``"static"`` or ``"dynamic"``.
        seed: default seed for the first :meth:`reset`.
        device: torch device of the underlying simulator.
        **overrides: any :class:`~flock_torchrl.envs.FlockingConfig` field, e.g. ``n_robots=5``.

    Examples:
        >>> from flock_torchrl.envs import FlockingParallelEnv
        >>> env = FlockingParallelEnv(scenario="static", seed=0)
        >>> obs, infos = env.reset()
        >>> sorted(obs)
        ['robot_0', 'robot_1', 'robot_2']
        >>> actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        >>> obs, rewards, terminations, truncations, infos = env.step(actions)
    """

    metadata = {"name": "flocking_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, scenario: str = "static", seed: int | None = None, device: str = "cpu", **overrides: Any):
        self._env = FlockingEnv(num_envs=1, scenario=scenario, seed=seed, device=device, **overrides)
        self.config = self._env.config
        self.possible_agents = [f"robot_{i}" for i in range(self.config.n_robots)]
        self.agents: list[str] = []
        self.render_mode = None
        obs_dim = self._env.observation_spec["agents", "observation"].shape[-1]
        force = self.config.max_force
        self._observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self._action_space = spaces.Box(-force, force, shape=(2,), dtype=np.float32)
        self._td: TensorDict | None = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    @property
    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The true state of the arena (``[N, 2]`` robots, ``[M, 2]`` obstacles, ``[2]`` target)."""
        if self._td is None:
            raise RuntimeError("call reset() before reading the state")
        return {key: value[0] for key, value in self._td["state"].items()}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._env.set_seed(seed)
        self._td = self._env.reset()
        self.agents = list(self.possible_agents)
        observations = self._per_agent(self._td["agents", "observation"][0])
        return observations, {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"missing actions for agents {sorted(missing)}")
        stacked = np.stack([np.asarray(actions[agent], dtype=np.float32).reshape(2) for agent in self.agents])
        action = torch.as_tensor(stacked, device=self._env.device).unsqueeze(0)
        td = self._td.clone(False).set(("agents", "action"), action)
        out = self._env.step(td)["next"]
        self._td = out
        observations = self._per_agent(out["agents", "observation"][0])
        rewards = {a: float(r) for a, r in zip(self.agents, out["agents", "reward"][0, :, 0].tolist())}
        terminated = bool(out["terminated"].item())
        truncated = bool(out["truncated"].item())
        info_terms = {key: out["agents", "info", key][0, :, 0].tolist() for key in REWARD_TERM_KEYS}
        infos = {a: {key: values[i] for key, values in info_terms.items()} for i, a in enumerate(self.agents)}
        terminations = {agent: terminated for agent in self.agents}
        truncations = {agent: truncated for agent in self.agents}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _per_agent(self, observation: torch.Tensor) -> dict[str, np.ndarray]:
        array = observation.detach().cpu().numpy().astype(np.float32)
        return {agent: array[i] for i, agent in enumerate(self.possible_agents)}

    def render(self) -> None:
        """No live rendering: use :func:`flock_torchrl.plotting` on a rollout instead."""
        return None

    def close(self) -> None:
        self._td = None
