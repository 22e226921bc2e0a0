"""A PettingZoo ``ParallelEnv`` view of :class:`~flock_torchrl.envs.FlockingEnv` (one arena, same simulator)."""
from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv
from tensordict import TensorDictBase

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.envs.flocking import RENDER_MODES, FlockingEnv
from flock_torchrl.envs.rewards import REWARD_TERM_KEYS

# The flat state's blocks, in order: the ("state", ...) entries of FlockingEnv.
STATE_LAYOUT = ("robot_pos", "robot_vel", "obstacle_pos", "obstacle_vel", "target_pos", "step_count")
# float32 rounding of a norm clip can leave a speed a few ulps above its limit; the state box allows for it.
_ROUNDING_SLACK = 4 * float(np.finfo(np.float32).eps)


class FlockingParallelEnv(ParallelEnv):
    """The flocking task as a PettingZoo parallel environment with agents ``robot_0 .. robot_{N-1}``.

    It drives a one-env :class:`FlockingEnv`, so both APIs share every line of the simulation. Episodes end
    by truncation after ``max_steps`` steps.

    * ``infos[agent]`` holds the agent's unweighted reward terms (the keys of
      :data:`~flock_torchrl.envs.REWARD_TERM_KEYS`, as in ``("next", "agents", "info", ...)``) at every step,
      and the same keys with zeros at :meth:`reset`, so a wrapper that reads its spec from the reset infos
      (TorchRL's ``PettingZooWrapper``) sees every term.
    * :meth:`state` is the true state, the ``("state", ...)`` entries of the TorchRL env flattened in the
      order of :data:`STATE_LAYOUT` into one float32 vector; :attr:`state_space` is its Box.
    * Actions are handled exactly as :class:`FlockingEnv` handles them, by the same code: a finite action
      outside the Box ``[-F, F]^2`` is scaled down along its direction to the force of norm ``F``; a NaN or inf
      action raises ``ValueError`` naming the value. Actions keep their dtype up to the simulator (a float64
      ``1e39`` is clipped, not turned into inf by a float32 cast). An action is 2 real numbers: a numpy array,
      a list or tuple, or a torch tensor (detached, moved to the simulator's device); anything else, a missing
      agent, or an agent that is not running raises ``ValueError`` naming it.
    * :meth:`reset` takes ``seed`` as :meth:`FlockingEnv.set_seed` does (a Python or numpy int in ``[0, 2**64)``);
      ``options`` (a dict or ``None``) are accepted and ignored, as PettingZoo's API test expects.
    * ``render_mode="rgb_array"``: :meth:`render` returns the frame :meth:`FlockingEnv.render` draws. There is
      no window, so ``"human"`` (and any other mode) raises ``ValueError`` naming the supported modes.

    Args:
        scenario: ``"free"``, ``"static"`` or ``"dynamic"``.
        seed: default seed for the first :meth:`reset`.
        device: torch device of the underlying simulator.
        render_mode: ``None`` or ``"rgb_array"``.
        **overrides: any :class:`~flock_torchrl.envs.FlockingConfig` field, e.g. ``n_robots=5``.

    Examples:
        >>> from flock_torchrl.envs import FlockingParallelEnv
        >>> env = FlockingParallelEnv(scenario="static", seed=0, render_mode="rgb_array")
        >>> obs, infos = env.reset()
        >>> sorted(obs)
        ['robot_0', 'robot_1', 'robot_2']
        >>> infos["robot_0"]["reward_goal"]
        0.0
        >>> actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        >>> obs, rewards, terminations, truncations, infos = env.step(actions)
        >>> env.state().shape == env.state_space.shape
        True
        >>> env.render().shape
        (320, 320, 3)
    """

    metadata = {"name": "flocking_v0", "render_modes": list(RENDER_MODES), "is_parallelizable": True}

    def __init__(
        self,
        scenario: str = "static",
        seed: int | None = None,
        device: str = "cpu",
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unsupported render_mode {render_mode!r}; expected None or one of {list(RENDER_MODES)}"
                             " (FlockingParallelEnv opens no window: show the rgb_array frames render() returns)")
        if "num_envs" in overrides:
            raise TypeError(f"FlockingParallelEnv drives one arena; num_envs={overrides['num_envs']!r} is not an "
                            "option (FlockingEnv(num_envs=...) steps a batch)")
        self._env = FlockingEnv(num_envs=1, scenario=scenario, seed=seed, device=device, **overrides)
        self.config = self._env.config
        self.possible_agents = self._env.agent_names
        self.agents: list[str] = []
        self.render_mode = render_mode
        obs_dim = self._env.observation_spec["agents", "observation"].shape[-1]
        force = self.config.max_force
        self._observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self._action_space = spaces.Box(-force, force, shape=(2,), dtype=np.float32)
        self.state_space = _state_box(self.config)
        self._td: TensorDictBase | None = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        """The observation Box of ``agent`` (one of :attr:`possible_agents`, else ``KeyError``)."""
        self._check_agent(agent)
        return self._observation_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        """The action Box ``[-F, F]^2`` of ``agent`` (one of :attr:`possible_agents`, else ``KeyError``)."""
        self._check_agent(agent)
        return self._action_space

    @property
    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The true state of the arena (``[N, 2]`` robots, ``[M, 2]`` obstacles, ``[2]`` target, ``[1]`` step)."""
        return {key: value[0] for key, value in self._current()["state"].items()}

    def state(self) -> np.ndarray:
        """The true state as one float32 vector: the :data:`STATE_LAYOUT` blocks, each flattened, concatenated."""
        state = self._current()["state"]
        return np.concatenate(
            [state[key][0].detach().cpu().numpy().astype(np.float32).reshape(-1) for key in STATE_LAYOUT]
        )

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Starts an episode (seeded with ``seed`` as :meth:`FlockingEnv.set_seed` seeds, if given); ``options``
        are ignored. Returns the observations and infos of every agent."""
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"reset options must be a dict or None, got {options!r}")
        if seed is not None:
            self._env.set_seed(seed)
        self._td = self._env.reset()
        self.agents = list(self.possible_agents)
        return self._per_agent(self._td["agents", "observation"][0]), self._infos(self._td)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One step of every running agent; ``actions`` maps each of :attr:`agents` to its force."""
        if not self.agents:
            raise RuntimeError("step() called without a running episode; call reset()")
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict {{agent: action}} over {self.agents}, "
                            f"got {type(actions).__name__} {actions!r}")
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"missing actions for agents {sorted(missing)}")
        unknown = [agent for agent in actions if agent not in self.agents]
        if unknown:
            raise ValueError(f"actions for unknown agent(s) {unknown}; the running agents are {self.agents}")
        action = torch.stack([self._agent_action(agent, actions[agent]) for agent in self.agents]).unsqueeze(0)
        td = self._td.clone(False).set(("agents", "action"), action)
        out = self._env.step(td)["next"]
        self._td = out
        observations = self._per_agent(out["agents", "observation"][0])
        rewards = {a: float(r) for a, r in zip(self.agents, out["agents", "reward"][0, :, 0].tolist())}
        terminated = bool(out["terminated"].item())
        truncated = bool(out["truncated"].item())
        infos = self._infos(out)
        terminations = {agent: terminated for agent in self.agents}
        truncations = {agent: truncated for agent in self.agents}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """The current frame (``render_mode="rgb_array"``), the one :meth:`FlockingEnv.render` draws; else ``None``."""
        if self.render_mode is None:
            return None
        self._current()
        return self._env.render(mode=self.render_mode)

    def close(self) -> None:
        """Ends the episode; :meth:`reset` starts a new one."""
        self._td = None
        self.agents = []

    # ------------------------------------------------------------------ helpers
    def _current(self) -> TensorDictBase:
        if self._td is None:
            raise RuntimeError("call reset() before reading the state")
        return self._td

    def _check_agent(self, agent: Any) -> None:
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")

    def _agent_action(self, agent: str, value: Any) -> torch.Tensor:
        if isinstance(value, torch.Tensor):  # kept a tensor: bfloat16 and device tensors have no numpy twin
            tensor = value.detach()
            real = not (tensor.dtype == torch.bool or tensor.is_complex())
            if tensor.numel() != 2 or not real or tensor.device.type == "meta":
                raise ValueError(f"action of {agent} must be 2 real numbers (a force), got {value!r}")
            return tensor.reshape(2).to(self._env.device)
        array = np.asarray(value)
        real = np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)
        if array.size != 2 or not real:
            raise ValueError(f"action of {agent} must be 2 numbers (a force), got {value!r}")
        return torch.as_tensor(array.reshape(2), device=self._env.device)

    def _infos(self, td: TensorDictBase) -> dict[str, dict[str, float]]:
        terms = {key: td["agents", "info", key][0, :, 0].tolist() for key in REWARD_TERM_KEYS}
        return {agent: {key: values[i] for key, values in terms.items()} for i, agent in enumerate(self.agents)}

    def _per_agent(self, observation: torch.Tensor) -> dict[str, np.ndarray]:
        array = observation.detach().cpu().numpy().astype(np.float32)
        return {agent: array[i] for i, agent in enumerate(self.possible_agents)}


def _state_box(config: FlockingConfig) -> spaces.Box:
    """Bounds of :meth:`FlockingParallelEnv.state`: arena walls, speed limits and the episode length."""
    n, m, half = config.n_robots, config.num_obstacles, config.arena_half_size
    blocks = {
        "robot_pos": (2 * n, half),
        "robot_vel": (2 * n, config.max_speed * (1 + _ROUNDING_SLACK)),
        "obstacle_pos": (2 * m, half),
        "obstacle_vel": (2 * m, config.obstacle_max_speed),
        "target_pos": (2, half),
    }
    high = np.concatenate([np.full(*blocks[key], dtype=np.float32) for key in STATE_LAYOUT if key in blocks])
    low = np.concatenate([-high, np.zeros(1, dtype=np.float32)])  # step_count, the last block, is in [0, max_steps]
    high = np.concatenate([high, np.full(1, config.max_steps, dtype=np.float32)])
    return spaces.Box(low, high, dtype=np.float32)
