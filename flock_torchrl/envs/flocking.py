"""The paper's flocking task as a vectorized TorchRL environment."""
from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import MarlGroupMapType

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
ACTION_KEY = (GROUP, "action")
RENDER_MODES = ("rgb_array",)
SEED_LIMIT = 2**64  # torch.Generator.manual_seed takes seeds in [0, 2**64)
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
    naming the value, the env and the robot (unless ``validate_actions=False``). Actions may be of any float or
    int dtype; a bool or complex action raises ``TypeError``, an action on another device than the env's (or a
    ``meta`` tensor) ``ValueError``, a step without an action ``KeyError``. :meth:`step` before the first
    :meth:`reset`, or on an env whose episode already ran ``max_steps`` steps and was not reset, raises
    ``RuntimeError`` (``rollout`` and ``step_and_maybe_reset`` reset such envs themselves).

    Seeding: ``reset(seed=s)`` is ``set_seed(s)`` followed by ``reset()`` (TorchRL seeds envs through
    :meth:`set_seed`; this spelling is the Gymnasium / PettingZoo one). A seed is a Python or numpy int in
    ``[0, 2**64)``; anything else raises naming it. ``reset`` takes no other keyword.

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
        n_agents: ``VmasEnv``'s name for the number of robots (TorchRL's multi-agent scripts pass it): the same as
            ``n_robots``; giving both with different values raises ``ValueError``.
        group_map: ``VmasEnv``'s agent grouping. Every robot is in the one group ``"agents"``, so
            ``MarlGroupMapType.ALL_IN_ONE_GROUP``, ``None`` or a dict equal to :attr:`group_map` are accepted; any
            other grouping (e.g. ``ONE_GROUP_PER_AGENT``) raises ``ValueError``.
        categorical_actions: accepted and ignored, as ``VmasEnv`` ignores it for continuous actions (it only
            chooses the encoding of discrete ones); must be a bool.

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
        n_agents: int | None = None,
        group_map: MarlGroupMapType | Mapping[str, list[str]] | None = None,
        categorical_actions: bool = True,
        **overrides: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if continuous_actions is not True:
            raise ValueError(f"FlockingEnv's actions are continuous forces; continuous_actions={continuous_actions!r}"
                             " is not supported")
        _check_options(validate_actions, compile_kernel, categorical_actions, config, auto_compile)
        config = config or FlockingConfig()
        if scenario is not None:
            overrides["scenario"] = scenario
        if n_agents is not None:
            overrides["n_robots"] = _n_robots_from_n_agents(n_agents, overrides.get("n_robots"))
        unknown = set(overrides) - set(FlockingConfig.__dataclass_fields__)
        if unknown:
            raise TypeError(f"unknown FlockingEnv option(s) {sorted(unknown)}")
        self.config = config.replace(**overrides) if overrides else config.validate()
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        if self.device.type == "meta":
            raise ValueError("FlockingEnv cannot run on the meta device: its state must hold data (use cpu or cuda)")
        self.num_envs = num_envs
        self.n_robots = self.config.n_robots
        self._check_group_map(group_map)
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
        # Host-side upper bound of max(step_count) (None: unknown), kept without a device sync: refusing a step past
        # max_steps reads the device only once an episode may have ended.
        self._step_bound: int | None = 0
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

    def _check_group_map(self, group_map: Any) -> None:
        """Raises ``ValueError`` unless ``group_map`` (the constructor's) asks for the one group ``"agents"``."""
        if group_map is None or group_map is MarlGroupMapType.ALL_IN_ONE_GROUP:
            return
        if isinstance(group_map, Mapping) and all(isinstance(v, (list, tuple)) for v in group_map.values()):
            if {key: list(value) for key, value in group_map.items()} == self.group_map:
                return
        raise ValueError(
            f"unsupported group_map {group_map!r}: FlockingEnv puts every robot in the one group {GROUP!r}; expected "
            f"None, MarlGroupMapType.ALL_IN_ONE_GROUP or {self.group_map} (per-robot data is "
            f"td[{GROUP!r}][..., i, :])"
        )

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, m, dev = self.num_envs, self.n_robots, self.n_obstacles, self.device
        force = self.config.max_force
        obs_dim = observation_dim(n, m, self.config.observed_neighbours)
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
        self.rng.manual_seed(_checked_seed(seed) if seed is not None else 0)

    # ------------------------------------------------------------------ reset / step
    def _reset(
        self, tensordict: TensorDictBase | None = None, seed: int | None = None, **kwargs: Any
    ) -> TensorDictBase:
        if kwargs:
            raise TypeError(
                f"FlockingEnv.reset() got unexpected keyword argument(s) {sorted(kwargs)}; it takes a tensordict "
                "(with an optional '_reset' mask) and seed"
            )
        if seed is not None:
            self._set_seed(seed)  # reset(seed=s) is set_seed(s) followed by reset()
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is not None and mask.dtype != torch.bool:
            raise TypeError(f"the '_reset' mask must be a bool tensor of shape [{self.num_envs}, 1], got {mask.dtype}")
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
        if count == self.num_envs:
            self._step_bound = 0  # else the bound of the envs not reset still holds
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
        action = tensordict.get(ACTION_KEY, None)
        if action is None:
            raise KeyError(f"step() needs the action {ACTION_KEY} in its tensordict, which has none: set "
                           f"td{list(ACTION_KEY)} (from a policy, or env.rand_action(td))")
        largest = self._check_action(action)
        self._check_episodes_running()
        self._pos, self._vel, obstacle_pos, obstacle_vel, observation, reward, self._info = self._run_kernel(
            self._bounded_action(action, largest).permute(1, 2, 0)
        )
        if self.config.dynamic_obstacles and self.n_obstacles:
            self._obstacle_pos, self._obstacle_vel = obstacle_pos, obstacle_vel
            self._refresh_public_world()
        self._steps = self._steps + 1
        self._step_bound += 1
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

    def _check_episodes_running(self) -> None:
        """Raises ``RuntimeError`` naming the envs whose episode already ran ``max_steps`` steps.

        Reads the device only when the host-side bound of the step counts says an episode may have ended.
        """
        limit = self.config.max_steps
        if self._step_bound is not None and self._step_bound < limit:
            return
        steps = self._steps.reshape(-1)
        self._step_bound = int(steps.max())
        if self._step_bound >= limit:
            ended = (steps >= limit).nonzero().squeeze(-1).tolist()
            raise RuntimeError(
                f"env(s) {ended} already ran max_steps={limit} steps (step_count {steps[ended[0]].item()}) and were "
                "not reset: reset them (env.reset(), or a '_reset' mask) before stepping again; env.rollout(...) "
                "and env.step_and_maybe_reset(...) do that themselves"
            )

    def _check_action(self, action: Any) -> float | None:
        """Raises on an action that is not a real tensor of the env's device and shape, or (with
        ``validate_actions``) on a NaN or inf; returns ``max |action|`` when validated (the one device sync of the
        step), else ``None``."""
        if not isinstance(action, torch.Tensor):
            raise TypeError(f"action {ACTION_KEY} must be a torch.Tensor, got {type(action).__name__} {action!r}")
        if action.dtype == torch.bool or action.is_complex():
            raise TypeError(f"action {ACTION_KEY} must hold real forces (a float or int dtype), got {action.dtype}")
        if action.device != self.device:
            raise ValueError(f"action {ACTION_KEY} is on device {action.device}; this FlockingEnv runs on "
                             f"{self.device} (move it with .to(env.device))")
        expected = (self.num_envs, self.n_robots, 2)
        if tuple(action.shape) != expected:
            raise ValueError(f"action {ACTION_KEY} must have shape {list(expected)}, got {list(action.shape)}")
        if not self.validate_actions:
            return None
        # NaN propagates through max, inf stays inf; detached, so that an action that requires grad reads alike
        largest = float(action.detach().abs().max())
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
        if isinstance(env_index, bool) or not isinstance(env_index, int) or not 0 <= env_index < self.num_envs:
            raise ValueError(f"env_index {env_index!r} out of range for a batch of {self.num_envs} envs "
                             f"(an int in [0, {self.num_envs}))")
        if agent_index_focus is not None and (
            isinstance(agent_index_focus, bool) or not isinstance(agent_index_focus, int)
            or not 0 <= agent_index_focus < self.n_robots
        ):
            raise ValueError(f"agent_index_focus {agent_index_focus!r} out of range for {self.n_robots} agents "
                             f"(None or an int in [0, {self.n_robots}))")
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
        shape mismatch, naming the tensor, and ``KeyError`` naming the entries a state lacks)."""
        needed = (*_SAVED_TENSORS, "info", "rng")
        missing = list(needed) if not isinstance(state, Mapping) else [key for key in needed if key not in state]
        if missing:
            raise KeyError(f"saved env state lacks {missing}; expected what FlockingEnv.state_dict() returns")
        for name in _SAVED_TENSORS:
            current, saved = getattr(self, name), state[name]
            if saved.shape != current.shape:
                raise ValueError(f"saved env state {name} has shape {list(saved.shape)}; "
                                 f"this env has {list(current.shape)}")
            setattr(self, name, saved.to(device=current.device, dtype=current.dtype))
        self._info = {key: value.to(self.device) for key, value in state["info"].items()}
        self._started = bool(state.get("started", True))  # a state saved mid-run comes from a reset env
        self._step_bound = None  # read from the restored step counts at the next step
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
                self._steps, self._step_bound = value, None
            else:
                setattr(self, _STATE_LAYOUT[key], value)
        self._refresh_public_world()
        flags = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return self._output(self._observe_current(), flags, flags, reward=None)

    def _converted_state(self, key: str, value: Any) -> torch.Tensor:
        """One ``set_state`` entry checked (key, finiteness after the cast, shape) in the internal layout."""
        if key == "step_count":
            value = torch.as_tensor(value, device=self.device)
            if value.dtype == torch.bool or value.is_complex():
                raise TypeError(f"state 'step_count' must hold whole numbers, got dtype {value.dtype}")
            _check_finite(key, value)
            limit = self.config.max_steps
            whole = value.round() if value.is_floating_point() else value
            bad = ((value < 0) | (value > limit) | (value != whole)).reshape(-1)
            if bool(bad.any()):
                raise ValueError(f"state 'step_count' must hold whole numbers in [0, max_steps={limit}], "
                                 f"got {value.reshape(-1)[bad][0].item()}")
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


def _checked_seed(seed: Any) -> int:
    """``seed`` as an int in ``[0, 2**64)``; ``TypeError`` / ``ValueError`` naming it otherwise."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be a Python or numpy int in [0, 2**64) (TorchRL seeds an env through "
                        f"env.set_seed(seed)), got {seed!r} of type {type(seed).__name__}")
    if not 0 <= int(seed) < SEED_LIMIT:
        raise ValueError(f"seed must be an int in [0, 2**64), got {seed!r}")
    return int(seed)


def _n_robots_from_n_agents(n_agents: Any, n_robots: Any) -> int:
    """``n_agents`` (``VmasEnv``'s name for ``n_robots``) checked, and against an ``n_robots`` also given."""
    if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
        raise ValueError(f"n_agents (the number of robots, n_robots) must be an int >= 1, got {n_agents!r}")
    if n_robots is not None and n_robots != n_agents:
        raise ValueError(f"n_agents={n_agents!r} and n_robots={n_robots!r} conflict: both are the number of robots "
                         "(n_agents is VmasEnv's name for it); pass one of them")
    return n_agents


def _check_options(
    validate_actions: Any, compile_kernel: Any, categorical_actions: Any, config: Any, auto_compile: Any
) -> None:
    """Raises ``TypeError`` naming the first :class:`FlockingEnv` option whose value has the wrong type."""
    for name, value, accepted, expected in (
        ("validate_actions", validate_actions, (bool,), "a bool"),
        ("compile_kernel", compile_kernel, (bool, type(None)), "a bool or None"),
        ("categorical_actions", categorical_actions, (bool,), "a bool"),
        ("config", config, (FlockingConfig, type(None)), "a FlockingConfig or None"),
        ("auto_compile", auto_compile, (AutoCompile, type(None)), "an AutoCompile or None"),
    ):
        if not isinstance(value, accepted):
            raise TypeError(f"FlockingEnv option {name} must be {expected}, got {value!r}")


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
