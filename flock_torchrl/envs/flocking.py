"""The paper's flocking task as a vectorized TorchRL environment."""
from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.envs.kernel import (
    AutoCompile,
    Stepper,
    Topology,
    WorldState,
    cached_compiled_stepper,
    can_compile,
    geometry,
    is_cached,
    make_stepper,
    observe,
)
from flock_torchrl.envs.perception import observation_dim, obstacle_pair_votes, other_pair_index
from flock_torchrl.envs.render import draw_frame
from flock_torchrl.envs.rewards import REWARD_TERM_KEYS
from flock_torchrl.envs.spawn import draw_obstacles, draw_targets, start_positions

logger = logging.getLogger(__name__)

STATE_KEYS = ("robot_pos", "robot_vel", "obstacle_pos", "obstacle_vel", "target_pos")
GROUP = "agents"
RENDER_MODES = ("rgb_array",)
_SAVED_TENSORS = ("_pos", "_vel", "_obstacle_pos", "_obstacle_vel", "_target", "_steps")  # what state_dict holds
_STATE_LAYOUT = {"robot_pos": "_pos", "robot_vel": "_vel", "obstacle_pos": "_obstacle_pos",
                 "obstacle_vel": "_obstacle_vel", "target_pos": "_target"}  # state key -> env-last attribute


class FlockingEnv(EnvBase):
    """Multi-robot flocking (paper §III, §V.A) as a batched :class:`~torchrl.envs.EnvBase`.

    ``num_envs`` independent arenas are stepped together in the same tensor operations. Robots form the
    agent group ``"agents"`` of shape ``[B, N]``; ``done`` / ``terminated`` / ``truncated`` live at the root
    with shape ``[B, 1]``; episodes end by truncation after ``max_steps`` steps. The true state is reported
    under ``"state"`` and the unweighted reward terms under ``("agents", "info")``.

    It speaks TorchRL's multi-agent dialect as ``torchrl.envs.VmasEnv`` does (:attr:`n_agents`,
    :attr:`group_map`, :attr:`agent_names`, ``render(mode="rgb_array", env_index=0, agent_index_focus=None)``),
    so stock multi-agent scripts and ``torchrl.record.PixelRenderTransform`` take it unchanged.

    Actions: ``("agents", "action")`` ``[B, N, 2]`` are forces. The spec's box is ``[-F, F]`` per coordinate
    with ``F = robot_mass * max_accel``, and the dynamics clip every force to norm ``F`` (eq. (1) with the
    paper's acceleration clip). A *finite* action outside the box is therefore not rejected: it is scaled down
    along its own direction to norm ``F``, exactly, whatever its magnitude or dtype (a float64 ``1e39`` or a
    float32 ``3e38`` gives the full force ``F`` in its direction). A NaN or inf action raises ``ValueError``
    naming the value, the env and the robot (unless ``validate_actions=False``). :meth:`step` before the first
    :meth:`reset` raises ``RuntimeError``.

    Args:
        num_envs: batch size B.
        scenario: ``"free"``, ``"static"`` or ``"dynamic"`` (overrides ``config.scenario``).
        seed: seed of the env's own generator (``None`` draws one from torch's global RNG).
        device: torch device of every tensor.
        config: a :class:`FlockingConfig`; keyword ``overrides`` (e.g. ``n_robots=5``) replace its fields.
        validate_actions: raise on non-finite actions (one device sync per step).
        compile_kernel: run the step's tensor kernel through ``torch.compile`` (``True``), eagerly (``False``), or
            decide (``None``, the default): with at least ``auto_compile.min_envs`` envs, where inductor can
            build kernels, the env steps eagerly for ``auto_compile.after_steps`` steps and then switches to the
            compiled kernel (at once if this process already compiled one of the same config and ``num_envs``).
            The compile (10-35 s) is paid once per shape and process; a failed compile logs a warning and
            stays eager. Not TorchRL's ``compile=True``, which compiles the whole ``EnvBase.step`` and breaks
            its graph at every TensorDict operation.
        auto_compile: the thresholds of ``compile_kernel=None`` (:class:`~flock_torchrl.envs.kernel.AutoCompile`).
        continuous_actions: accepted for drop-in use where ``VmasEnv(..., continuous_actions=True)`` was built;
            the actions are always continuous forces, so ``False`` raises ``ValueError``.

    Examples:
        >>> from flock_torchrl.envs import FlockingEnv
        >>> env = FlockingEnv(num_envs=4, scenario="static", seed=0)
        >>> td = env.rollout(60)
        >>> td["agents", "observation"].shape
        torch.Size([4, 60, 3, 39])
        >>> td["next", "agents", "reward"].shape
        torch.Size([4, 60, 3, 1])
        >>> bool(td["next", "truncated"][:, -1].all())
        True
        >>> env.n_agents, env.group_map
        (3, {'agents': ['robot_0', 'robot_1', 'robot_2']})
        >>> env.render(mode="rgb_array", width=64, height=64).shape
        (64, 64, 3)
    """

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | None = None,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        config: FlockingConfig | None = None,
        validate_actions: bool = True,
        compile_kernel: bool | None = None,
        continuous_actions: bool = True,
        auto_compile: AutoCompile | None = None,
        **overrides: Any,
    ) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if continuous_actions is not True:
            raise ValueError(f"FlockingEnv's actions are continuous forces; continuous_actions={continuous_actions!r}"
                             " is not supported")
        config = config or FlockingConfig()
        if scenario is not None:
            overrides["scenario"] = scenario
        unknown = set(overrides) - set(FlockingConfig.__dataclass_fields__)
        if unknown:
            raise TypeError(f"unknown FlockingEnv option(s) {sorted(unknown)}")
        self.config = config.replace(**overrides) if overrides else config.validate()
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.n_robots = self.config.n_robots
        self._env_batch, self._agent_batch = torch.Size([num_envs]), torch.Size([num_envs, self.n_robots])
        self.n_obstacles = self.config.num_obstacles
        self.validate_actions = validate_actions
        self._dtype = torch.get_default_dtype()
        not_self = ~torch.eye(self.n_robots, dtype=torch.bool, device=self.device).unsqueeze(-1)
        self._topology = Topology(other_pair_index(self.n_robots, self.device), not_self, not_self.to(self._dtype),
                                  obstacle_pair_votes(self.n_obstacles, self.device, self._dtype))
        self._stepper = self._compiled_stepper() if compile_kernel else make_stepper(self._topology, self.config)
        self._compile_at_step = None if compile_kernel is not None else self._auto_compile_step(
            auto_compile or AutoCompile())
        self._kernel_steps = 0
        self._starts = start_positions(self.config, self.device, self._dtype)
        self._make_specs()
        self._allocate_state()
        self._started = False  # set by the first reset that covers every env
        self.rng = torch.Generator(device=self.device)
        self.set_seed(int(torch.empty((), dtype=torch.int64).random_().item()) if seed is None else seed)

    # ------------------------------------------------------------------ multi-agent dialect
    @property
    def n_agents(self) -> int:
        """Number of agents (robots) N in the group ``"agents"``."""
        return self.n_robots

    @property
    def agent_names(self) -> list[str]:
        """``["robot_0", ..., "robot_{N-1}"]``, in the order of the group's agent axis."""
        return [f"robot_{i}" for i in range(self.n_robots)]

    @property
    def group_map(self) -> dict[str, list[str]]:
        """``{"agents": agent_names}``: every robot in the one group ``"agents"``."""
        return {GROUP: self.agent_names}

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, m, dev = self.num_envs, self.n_robots, self.n_obstacles, self.device
        force = self.config.max_force
        obs_dim = observation_dim(n, m)
        info = Composite(
            {key: Unbounded(shape=(b, n, 1), device=dev) for key in REWARD_TERM_KEYS}, shape=(b, n), device=dev
        )
        agents_obs = Composite(
            observation=Unbounded(shape=(b, n, obs_dim), device=dev), info=info, shape=(b, n), device=dev
        )
        state = Composite(
            robot_pos=Unbounded(shape=(b, n, 2), device=dev),
            robot_vel=Unbounded(shape=(b, n, 2), device=dev),
            obstacle_pos=Unbounded(shape=(b, m, 2), device=dev),
            obstacle_vel=Unbounded(shape=(b, m, 2), device=dev),
            target_pos=Unbounded(shape=(b, 2), device=dev),
            step_count=Unbounded(shape=(b, 1), dtype=torch.int64, device=dev),
            shape=(b,),
            device=dev,
        )
        self.observation_spec = Composite(agents=agents_obs, state=state, shape=(b,), device=dev)
        self.action_spec = Composite(
            agents=Composite(
                action=Bounded(low=-force, high=force, shape=(b, n, 2), device=dev), shape=(b, n), device=dev
            ),
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded(shape=(b, n, 1), device=dev), shape=(b, n), device=dev),
            shape=(b,),
            device=dev,
        )
        flag = Categorical(n=2, shape=(b, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(b,), device=dev)

    def _allocate_state(self) -> None:
        # Env-last layout [K, 2, B] (env axis innermost): see flock_torchrl.envs.dynamics.
        b, n, m, dev, dt = self.num_envs, self.n_robots, self.n_obstacles, self.device, self._dtype
        self._pos = torch.zeros(n, 2, b, device=dev, dtype=dt)
        self._vel = torch.zeros(n, 2, b, device=dev, dtype=dt)
        self._obstacle_pos = torch.zeros(m, 2, b, device=dev, dtype=dt)
        self._obstacle_vel = torch.zeros(m, 2, b, device=dev, dtype=dt)
        self._target = torch.zeros(1, 2, b, device=dev, dtype=dt)
        self._steps = torch.zeros(b, 1, device=dev, dtype=torch.int64)
        self._info = {key: torch.zeros(b, n, 1, device=dev, dtype=dt) for key in REWARD_TERM_KEYS}
        self._refresh_public_world()

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed) if seed is not None else 0)

    # ------------------------------------------------------------------ reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            idx = torch.arange(self.num_envs, device=self.device)
        else:
            idx = mask.reshape(self.num_envs).nonzero().squeeze(-1)
        if idx.numel():
            self._respawn(idx)
        self._started = self._started or idx.numel() == self.num_envs
        flags = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return self._output(self._observe_current(), flags, flags, reward=None)

    def _respawn(self, idx: torch.Tensor) -> None:
        """Draws new episodes for the envs in ``idx``; out of place, so earlier outputs never change."""
        count, cfg = idx.numel(), self.config
        targets = draw_targets(count, cfg, self.rng, self.device, self._dtype)
        obstacle_pos, obstacle_vel = draw_obstacles(count, self._starts, targets, cfg, self.rng)
        self._pos = _assign_envs(self._pos, idx, self._starts.unsqueeze(-1))
        self._vel = _assign_envs(self._vel, idx, 0.0)
        self._target = _assign_envs(self._target, idx, targets.T.unsqueeze(0))
        self._obstacle_pos = _assign_envs(self._obstacle_pos, idx, obstacle_pos.permute(1, 2, 0))
        self._obstacle_vel = _assign_envs(self._obstacle_vel, idx, obstacle_vel.permute(1, 2, 0))
        self._steps = self._steps.index_put((idx,), torch.zeros((), dtype=torch.int64, device=self.device))
        zero = torch.zeros((), dtype=self._dtype, device=self.device)
        self._info = {key: value.index_put((idx,), zero) for key, value in self._info.items()}
        self._refresh_public_world()

    def _refresh_public_world(self) -> None:
        # Obstacles and targets change only at resets (and every step for moving obstacles): their public
        # [B, K, 2] copies are made then, not on every step. They are never modified in place.
        self._public_world = {
            "obstacle_pos": _public(self._obstacle_pos),
            "obstacle_vel": _public(self._obstacle_vel),
            "target_pos": _public(self._target).squeeze(1),
        }

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._started:
            raise RuntimeError("call reset() before step(): FlockingEnv has no episode to step yet")
        action = tensordict.get(("agents", "action"))
        largest = self._check_action(action)
        self._pos, self._vel, obstacle_pos, obstacle_vel, observation, reward, self._info = self._run_kernel(
            self._bounded_action(action, largest).permute(1, 2, 0)
        )
        if self.config.dynamic_obstacles and self.n_obstacles:
            self._obstacle_pos, self._obstacle_vel = obstacle_pos, obstacle_vel
            self._refresh_public_world()
        self._steps = self._steps + 1
        truncated = self._steps >= self.config.max_steps
        return self._output(observation, torch.zeros_like(truncated), truncated, reward=reward)

    # ------------------------------------------------------------------ the step kernel
    def _compiled_stepper(self) -> Stepper:
        return cached_compiled_stepper(self._topology, self.config, self.num_envs, self.device, self._dtype)

    def _auto_compile_step(self, policy: AutoCompile) -> int | None:
        """The kernel step after which ``compile_kernel=None`` compiles, or ``None`` if it never does."""
        if self.num_envs < policy.min_envs or not can_compile(self.device):
            return None
        return 0 if is_cached(self.config, self.num_envs, self.device, self._dtype) else policy.after_steps

    def _run_kernel(self, force: torch.Tensor) -> tuple:
        state = (self._pos, self._vel, self._obstacle_pos, self._obstacle_vel, self._target, force)
        self._kernel_steps += 1
        if self._compile_at_step is not None and self._kernel_steps > self._compile_at_step:
            self._compile_at_step = None
            compiled = self._compiled_stepper()
            try:
                result = compiled(*state)  # the first call compiles
            except Exception as error:  # noqa: BLE001 - a failed compile must not end a run: eager computes the same
                logger.warning("torch.compile of the step kernel failed (%s); FlockingEnv stays eager", error)
            else:
                self._stepper = compiled
                return result
        return self._stepper(*state)

    # ------------------------------------------------------------------ helpers
    def _world(self) -> WorldState:
        return WorldState(self._pos, self._vel, self._obstacle_pos, self._obstacle_vel, self._target)

    def _observe_current(self) -> torch.Tensor:
        world = self._world()
        return observe(world, geometry(world), self._topology, self.config)

    def _check_action(self, action: torch.Tensor) -> float | None:
        """Raises on a wrong shape, or (with ``validate_actions``) a NaN or inf; returns ``max |action|`` when
        validated (the one device sync of the step), else ``None``."""
        expected = (self.num_envs, self.n_robots, 2)
        if tuple(action.shape) != expected:
            raise ValueError(f"action ('agents', 'action') must have shape {list(expected)}, got {list(action.shape)}")
        if not self.validate_actions:
            return None
        largest = float(action.abs().max())  # NaN propagates through max, inf stays inf
        if not math.isfinite(largest):
            bad = ~torch.isfinite(action)
            env, robot, coord = bad.nonzero()[0].tolist()
            envs = bad.flatten(1).any(1).nonzero().squeeze(-1).tolist()
            raise ValueError(
                f"non-finite (NaN or inf) action {action[env, robot, coord].item()} for robot {robot} "
                f"in env {env}; affected env(s) {envs}"
            )
        return largest

    def _bounded_action(self, action: torch.Tensor, largest: float | None = None) -> torch.Tensor:
        """The action in the simulator's dtype, each force scaled down along its direction into the box.

        Forces whose largest coordinate exceeds ``F`` are divided by ``max|coordinate| / F`` before the cast, so
        no value overflows the simulator's dtype (a float64 ``1e39``) and the norm clip never overflows
        (a float32 ``3e38``). In-box forces are divided by exactly 1 and pass unchanged. The dynamics then
        clip the norm to ``F``, which gives the force of norm ``F`` in the action's direction.
        ``largest`` (``max |action|``, from :meth:`_check_action`) at most ``F`` skips those divisions by 1.
        """
        if not action.is_floating_point():
            action = action.to(self._dtype)
        force = self.config.max_force
        if largest is not None and largest <= force:
            return action.to(self._dtype)
        excess = action.abs().amax(-1, keepdim=True).clamp_min(force) / force
        return (action / excess).to(self._dtype)

    def _output(
        self,
        observation: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        reward: torch.Tensor | None,
    ) -> TensorDictBase:
        # Every entry below is a fresh tensor of the spec's shape, dtype and device: the tensordicts are built
        # without TensorDict's per-entry validation, which costs more than the step's own bookkeeping.
        env_batch, agent_batch, device = self._env_batch, self._agent_batch, self.device
        agents = {
            "observation": observation,
            "info": TensorDict._new_unsafe(dict(self._info), batch_size=agent_batch, device=device, nested=False),
        }
        if reward is not None:
            agents["reward"] = reward
        state = {"robot_pos": _public(self._pos), "robot_vel": _public(self._vel), **self._public_world,
                 "step_count": self._steps}
        source = {
            "agents": TensorDict._new_unsafe(agents, batch_size=agent_batch, device=device, nested=False),
            "state": TensorDict._new_unsafe(state, batch_size=env_batch, device=device, nested=False),
            "done": terminated | truncated,
            "terminated": terminated,
            "truncated": truncated,
        }
        return TensorDict._new_unsafe(source, batch_size=env_batch, device=device, nested=False)

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        mode: str = "rgb_array",
        env_index: int = 0,
        agent_index_focus: int | None = None,
        width: int | None = None,
        height: int | None = None,
    ) -> np.ndarray:
        """An ``[height, width, 3]`` uint8 RGB frame of arena ``env_index`` in its current state (headless).

        Drawn with numpy by :func:`~flock_torchrl.envs.render.draw_frame`: walls, the target disk and ρ_g,
        obstacles and their ρ_o circle, communication links (‖p_i − p_j‖ ≤ ρ_c) and the robots. The
        signature is ``VmasEnv.render``'s, so ``torchrl.record.PixelRenderTransform(mode="rgb_array")`` and
        stock rendering callbacks take it unchanged.

        Args:
            mode: only ``"rgb_array"`` (there is no window to draw in).
            env_index: which arena of the batch.
            agent_index_focus: ``None`` shows the whole arena; a robot index centres the view on that robot.
            width: frame width in pixels (default :class:`~flock_torchrl.envs.render.FrameStyle`'s).
            height: frame height in pixels (same default source).

        Examples:
            >>> env = FlockingEnv(num_envs=2, scenario="static", seed=0)
            >>> _ = env.reset()
            >>> frame = env.render(env_index=1, width=96, height=80)
            >>> frame.shape, frame.dtype
            ((80, 96, 3), dtype('uint8'))
        """
        if mode not in RENDER_MODES:
            raise ValueError(f"unsupported render mode {mode!r}; FlockingEnv renders only {list(RENDER_MODES)}")
        if not isinstance(env_index, int) or not 0 <= env_index < self.num_envs:
            raise ValueError(f"env_index {env_index!r} out of range for a batch of {self.num_envs} envs")
        if agent_index_focus is not None and (
            not isinstance(agent_index_focus, int) or not 0 <= agent_index_focus < self.n_robots
        ):
            raise ValueError(f"agent_index_focus {agent_index_focus!r} out of range for {self.n_robots} agents")
        if not self._started:
            raise RuntimeError("call reset() before render(): FlockingEnv has no episode to draw yet")
        robots, obstacles, target = (
            tensor[..., env_index].detach().to("cpu", torch.float64).numpy()
            for tensor in (self._pos, self._obstacle_pos, self._target)
        )
        return draw_frame(robots, obstacles, target[0], self.config, width, height, agent_index_focus)

    # ------------------------------------------------------------------ public state access
    def state_dict(self) -> dict[str, Any]:
        """Everything the next ``step`` reads: robots, obstacles, targets, step counts, the last reward terms and
        the generator, so that a checkpointed env continues exactly where it stopped (no reset).

        Examples:
            >>> env, twin = FlockingEnv(num_envs=2, seed=0), FlockingEnv(num_envs=2, seed=1)
            >>> td = env.reset()
            >>> twin.load_state_dict(env.state_dict())
            >>> action = env.full_action_spec.zero()
            >>> a, b = env.step(td.update(action)), twin.step(td.clone().update(action))
            >>> bool((a["next", "state", "robot_pos"] == b["next", "state", "robot_pos"]).all())
            True
        """
        return {
            **{name: getattr(self, name).clone() for name in _SAVED_TENSORS},
            "info": {key: value.clone() for key, value in self._info.items()},
            "rng": self.rng.get_state(),
            "started": self._started,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict` into an env of the same batch size and config (raises ``ValueError`` on a
        shape mismatch, naming the tensor)."""
        for name in _SAVED_TENSORS:
            current, saved = getattr(self, name), state[name]
            if saved.shape != current.shape:
                raise ValueError(f"saved env state {name} has shape {list(saved.shape)}; "
                                 f"this env has {list(current.shape)}")
            setattr(self, name, saved.to(device=current.device, dtype=current.dtype))
        self._info = {key: value.to(self.device) for key, value in state["info"].items()}
        self._started = bool(state.get("started", True))  # a state saved mid-run comes from a reset env
        self._refresh_public_world()
        self.rng.set_state(state["rng"].cpu())

    def set_state(self, **state: torch.Tensor) -> TensorDictBase:
        """Overwrites parts of the true state and returns the resulting observation tensordict.

        Keys are those of ``("state", ...)``: ``robot_pos`` / ``robot_vel`` ``[B, N, 2]``, ``obstacle_pos`` /
        ``obstacle_vel`` ``[B, M, 2]``, ``target_pos`` ``[B, 2]``, ``step_count`` ``[B, 1]``. Useful to replay a
        recorded state, to build hand-made test cases, or to start episodes from a custom formation. A NaN or
        inf value raises ``ValueError`` naming the key.

        Examples:
            >>> env = FlockingEnv(num_envs=1, scenario="free", seed=0)
            >>> _ = env.reset()
            >>> td = env.set_state(robot_pos=torch.tensor([[[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]]))
            >>> td["state", "robot_pos"][0, 1].tolist()
            [0.10000000149011612, 0.0]
        """
        converted = {key: self._converted_state(key, value) for key, value in state.items()}
        for key, value in converted.items():  # assigned only once every key has passed its checks
            if key == "step_count":
                self._steps = value
            else:
                setattr(self, _STATE_LAYOUT[key], value)
        self._refresh_public_world()
        flags = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return self._output(self._observe_current(), flags, flags, reward=None)

    def _converted_state(self, key: str, value: Any) -> torch.Tensor:
        """One ``set_state`` entry checked (key, finiteness after the cast, shape) in the internal layout."""
        if key == "step_count":
            value = torch.as_tensor(value, device=self.device)
            _check_finite(key, value)
            return value.to(torch.int64).reshape(self.num_envs, 1).clone()
        if key not in _STATE_LAYOUT:
            raise KeyError(f"unknown state key {key!r}; expected one of {sorted([*_STATE_LAYOUT, 'step_count'])}")
        value = torch.as_tensor(value, device=self.device, dtype=self._dtype)
        _check_finite(key, value)  # after the cast: a float64 1e39 becomes inf here
        if key == "target_pos":
            value = value.unsqueeze(1)
        expected = (self.num_envs, getattr(self, _STATE_LAYOUT[key]).shape[0], 2)
        if tuple(value.shape) != expected:
            raise ValueError(f"state {key!r} must have shape {list(expected)}, got {list(value.shape)}")
        return value.permute(1, 2, 0).contiguous()


def _check_finite(key: str, value: torch.Tensor) -> None:
    """Raises ``ValueError`` naming ``key`` and the first bad value if ``value`` holds a NaN or inf."""
    if value.is_floating_point() and not bool(torch.isfinite(value).all()):
        first = value.reshape(-1)[~torch.isfinite(value.reshape(-1))][0].item()
        raise ValueError(f"state {key!r} must be finite, got {first}")


def _public(env_last: torch.Tensor) -> torch.Tensor:
    """``[K, 2, B]`` -> ``[B, K, 2]`` contiguous, so that handed-out state never aliases internal buffers."""
    k, _, b = env_last.shape
    return env_last.reshape(2 * k, b).t().contiguous().reshape(b, k, 2)


def _assign_envs(planar: torch.Tensor, idx: torch.Tensor, value: torch.Tensor | float) -> torch.Tensor:
    """Copy of an env-last ``[..., B]`` tensor with the env columns ``idx`` replaced by ``value``."""
    out = planar.clone()
    out[..., idx] = value
    return out
